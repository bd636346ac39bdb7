# The shared token of the coordinator and its workers.
#
# Do not apply the placeholder: the coordinator's init container refuses to start with it. Either
# replace the value below with the output of `openssl rand -hex 32`, or (better: no token in a file
# under version control) delete this file from kustomization.yaml and create the Secret directly:
#
#   kubectl create secret generic wvbi-token --from-literal=token="$(openssl rand -hex 32)"
#
# Rotating it: update the Secret, then `kubectl rollout restart statefulset/wvbi-coordinator
# deployment/wvbi-worker` (workers with the old token exit 3 and are restarted with the new one).
apiVersion: v1
kind: Secret
metadata:
  name: wvbi-token
  labels:
    app.kubernetes.io/name: wvbi
type: Opaque
stringData:
  token: REPLACE_ME_WITH_openssl_rand_hex_32
