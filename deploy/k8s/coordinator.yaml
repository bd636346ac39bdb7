# The wvbi coordinator: one `wvbi serve` pod with its SQLite store on a PersistentVolumeClaim, a
# Service on 50051 for the workers, and gRPC probes against grpc.health.v1.Health.
#
# The campaign is the one embedded in the image (/opt/wvbi/examples); to run your own, build an image
# FROM this one with `COPY my-campaign/ /opt/wvbi/campaign/`, or mount a ConfigMap (see the
# commented lines and deploy/README.md) and change the path in `args`.
#
# Plain gRPC inside the cluster (--insecure): the Kubernetes gRPC probe cannot speak TLS. Requests
# still need the token; restrict who can reach port 50051 with a NetworkPolicy if the cluster is
# shared.
#
# Once the campaign is complete serve exits 0, and since a StatefulSet always restarts its pod,
# scale it to 0 then (deploy/README.md, "Kubernetes": fetching results).
apiVersion: v1
kind: Service
metadata:
  name: wvbi-coordinator
  labels:
    app.kubernetes.io/name: wvbi
    app.kubernetes.io/component: coordinator
spec:
  selector:
    app.kubernetes.io/name: wvbi
    app.kubernetes.io/component: coordinator
  ports:
    - name: grpc
      port: 50051
      targetPort: grpc
      protocol: TCP
      appProtocol: grpc
---
# The StatefulSet's governing (headless) Service: a stable DNS name for the pod.
apiVersion: v1
kind: Service
metadata:
  name: wvbi-coordinator-headless
  labels:
    app.kubernetes.io/name: wvbi
    app.kubernetes.io/component: coordinator
spec:
  clusterIP: None
  publishNotReadyAddresses: true
  selector:
    app.kubernetes.io/name: wvbi
    app.kubernetes.io/component: coordinator
  ports:
    - name: grpc
      port: 50051
      targetPort: grpc
---
apiVersion: apps/v1
kind: StatefulSet
metadata:
  name: wvbi-coordinator
  labels:
    app.kubernetes.io/name: wvbi
    app.kubernetes.io/component: coordinator
spec:
  replicas: 1            # exactly one: the store is a single SQLite file
  serviceName: wvbi-coordinator-headless
  podManagementPolicy: OrderedReady
  updateStrategy:
    type: RollingUpdate
  selector:
    matchLabels:
      app.kubernetes.io/name: wvbi
      app.kubernetes.io/component: coordinator
  template:
    metadata:
      labels:
        app.kubernetes.io/name: wvbi
        app.kubernetes.io/component: coordinator
    spec:
      terminationGracePeriodSeconds: 60
      enableServiceLinks: false
      automountServiceAccountToken: false
      securityContext:
        runAsNonRoot: true
        runAsUser: 10001
        runAsGroup: 10001
        fsGroup: 10001
        fsGroupChangePolicy: OnRootMismatch
        seccompProfile:
          type: RuntimeDefault
      initContainers:
        - name: check-token
          image: wvbi
          args:
            - /bin/sh
            - -c
            - |
              if grep -q REPLACE_ME /etc/wvbi/token/token; then
                echo "the wvbi-token Secret still holds its placeholder: see deploy/k8s/secret.yaml" >&2
                exit 1
              fi
          volumeMounts:
            - name: token
              mountPath: /etc/wvbi/token
              readOnly: true
          securityContext:
            allowPrivilegeEscalation: false
            readOnlyRootFilesystem: true
            capabilities:
              drop: ["ALL"]
          resources:
            requests:
              cpu: 10m
              memory: 16Mi
            limits:
              memory: 64Mi
      containers:
        - name: coordinator
          image: wvbi
          # ENTRYPOINT is tini; these are the command and its arguments.
          args:
            - wvbi
            - serve
            - /opt/wvbi/examples/paper.toml
            - --listen
            - 0.0.0.0:50051
            - --db
            - /var/lib/wvbi/campaign.sqlite
            - --token-file
            - /etc/wvbi/token/token
            - --insecure
          ports:
            - name: grpc
              containerPort: 50051
              protocol: TCP
          startupProbe:          # loading the campaign (the bridge's FE modes) may take a while
            grpc:
              port: 50051
              service: wvbi.v1.Coordinator
            periodSeconds: 5
            failureThreshold: 120
          readinessProbe:
            grpc:
              port: 50051
              service: wvbi.v1.Coordinator
            periodSeconds: 10
            timeoutSeconds: 5
            failureThreshold: 3
          livenessProbe:
            grpc:
              port: 50051
              service: wvbi.v1.Coordinator
            periodSeconds: 20
            timeoutSeconds: 5
            failureThreshold: 6
          resources:
            requests:
              cpu: 500m
              memory: 512Mi
            limits:
              cpu: "2"
              memory: 2Gi
          securityContext:
            allowPrivilegeEscalation: false
            readOnlyRootFilesystem: true
            capabilities:
              drop: ["ALL"]
          volumeMounts:
            - name: data
              mountPath: /var/lib/wvbi
            - name: token
              mountPath: /etc/wvbi/token
              readOnly: true
            # - name: campaign               # a campaign from a ConfigMap (see the volume below)
            #   mountPath: /etc/wvbi/campaign
            #   readOnly: true
            - name: tmp
              mountPath: /tmp
      volumes:
        - name: token
          secret:
            secretName: wvbi-token
            defaultMode: 0440
        # - name: campaign
        #   configMap:
        #     name: wvbi-campaign            # kustomization.yaml: configMapGenerator
        - name: tmp
          emptyDir:
            sizeLimit: 1Gi
  volumeClaimTemplates:
    - metadata:
        name: data
        labels:
          app.kubernetes.io/name: wvbi
          app.kubernetes.io/component: coordinator
      spec:
        accessModes: ["ReadWriteOnce"]   # a local-disk class: SQLite's WAL wants one host, not NFS
        # storageClassName: fast-ssd
        resources:
          requests:
            storage: 10Gi
