# wvbi workers: a Deployment of stateless pods that fetch everything (campaign, bridge, tables) from
# the coordinator over gRPC. Scale freely (kubectl scale deployment/wvbi-worker --replicas=N); a pod
# that is deleted, evicted or drained gets SIGTERM, hands back the jobs it has not started, finishes
# the running ones and exits 0 well within terminationGracePeriodSeconds.
#
# A Deployment rather than a Job: a worker stopped by a drain also exits 0, which a Job would count as
# a completion and not replace. When the campaign is complete the workers exit 0 and are restarted
# (then exit again, or wait for a coordinator that is gone): scale to 0 or delete them then.
#
# Threads follow the CPU limit (--threads from limits.cpu); the record cache (--cache-mb) must fit in
# the memory limit together with the solver (a paper-size wind record is about 300 MB as f64).
apiVersion: apps/v1
kind: Deployment
metadata:
  name: wvbi-worker
  labels:
    app.kubernetes.io/name: wvbi
    app.kubernetes.io/component: worker
spec:
  replicas: 4
  revisionHistoryLimit: 2
  strategy:
    type: RollingUpdate
    rollingUpdate:
      maxUnavailable: 25%
      maxSurge: 0
  selector:
    matchLabels:
      app.kubernetes.io/name: wvbi
      app.kubernetes.io/component: worker
  template:
    metadata:
      labels:
        app.kubernetes.io/name: wvbi
        app.kubernetes.io/component: worker
    spec:
      terminationGracePeriodSeconds: 120
      enableServiceLinks: false
      automountServiceAccountToken: false
      securityContext:
        runAsNonRoot: true
        runAsUser: 10001
        runAsGroup: 10001
        fsGroup: 10001
        seccompProfile:
          type: RuntimeDefault
      affinity:
        podAntiAffinity:          # spread workers over nodes when there is room
          preferredDuringSchedulingIgnoredDuringExecution:
            - weight: 50
              podAffinityTerm:
                topologyKey: kubernetes.io/hostname
                labelSelector:
                  matchLabels:
                    app.kubernetes.io/name: wvbi
                    app.kubernetes.io/component: worker
      containers:
        - name: worker
          image: wvbi
          # ENTRYPOINT is tini; these are the command and its arguments ($(VAR) is expanded by Kubernetes).
          args:
            - wvbi-worker
            - --coordinator
            - http://wvbi-coordinator:50051
            - --token-file
            - /etc/wvbi/token/token
            - --threads
            - $(WVBI_THREADS)
            - --cache-mb
            - "2048"
            - --name
            - $(POD_NAME)
          env:
            - name: POD_NAME
              valueFrom:
                fieldRef:
                  fieldPath: metadata.name
            - name: WVBI_THREADS
              valueFrom:
                resourceFieldRef:
                  containerName: worker
                  resource: limits.cpu
                  divisor: "1"
          resources:
            requests:
              cpu: "4"
              memory: 4Gi
            limits:
              cpu: "4"
              memory: 6Gi
          securityContext:
            allowPrivilegeEscalation: false
            readOnlyRootFilesystem: true
            capabilities:
              drop: ["ALL"]
          volumeMounts:
            - name: token
              mountPath: /etc/wvbi/token
              readOnly: true
            - name: tmp
              mountPath: /tmp
      volumes:
        - name: token
          secret:
            secretName: wvbi-token
            defaultMode: 0440
        - name: tmp
          emptyDir:
            sizeLimit: 1Gi
