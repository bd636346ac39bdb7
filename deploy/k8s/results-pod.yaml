# Not part of kustomization.yaml: after the campaign, with the coordinator scaled to 0
#   kubectl scale statefulset/wvbi-coordinator --replicas=0
#   kubectl apply -f deploy/k8s/results-pod.yaml
#   kubectl wait --for=condition=Ready pod/wvbi-results --timeout=300s
#   kubectl cp wvbi-results:/var/lib/wvbi/results.csv results.csv
#   kubectl cp wvbi-results:/var/lib/wvbi/backup.sqlite wvbi.sqlite
#   kubectl delete pod wvbi-results
# It mounts the coordinator's volume (data-wvbi-coordinator-0), writes the results CSV and a
# consistent copy of the store next to the store, prints `wvbi status`, and waits an hour for the copy.
# Set the image as in kustomization.yaml (or apply with `kubectl kustomize` after adding it there).
apiVersion: v1
kind: Pod
metadata:
  name: wvbi-results
  labels:
    app.kubernetes.io/name: wvbi
    app.kubernetes.io/component: results
spec:
  restartPolicy: Never
  automountServiceAccountToken: false
  securityContext:
    runAsNonRoot: true
    runAsUser: 10001
    runAsGroup: 10001
    fsGroup: 10001
    seccompProfile:
      type: RuntimeDefault
  containers:
    - name: results
      image: registry.example.org/wvbi:0.1.0
      args:
        - /bin/sh
        - -c
        - |
          set -e
          wvbi results --db /var/lib/wvbi/campaign.sqlite --csv > /var/lib/wvbi/results.csv
          rm -f /var/lib/wvbi/backup.sqlite    # wvbi backup refuses to overwrite
          wvbi backup --db /var/lib/wvbi/campaign.sqlite --out /var/lib/wvbi/backup.sqlite
          wvbi status --db /var/lib/wvbi/campaign.sqlite
          touch /tmp/ready
          sleep 3600
      readinessProbe:
        exec:
          command: ["test", "-e", "/tmp/ready"]
        periodSeconds: 5
      securityContext:
        allowPrivilegeEscalation: false
        readOnlyRootFilesystem: true
        capabilities:
          drop: ["ALL"]
      resources:
        requests:
          cpu: 100m
          memory: 256Mi
        limits:
          memory: 2Gi
      volumeMounts:
        - name: data
          mountPath: /var/lib/wvbi
        - name: tmp
          mountPath: /tmp
  volumes:
    - name: data
      persistentVolumeClaim:
        claimName: data-wvbi-coordinator-0
    - name: tmp
      emptyDir: {}
