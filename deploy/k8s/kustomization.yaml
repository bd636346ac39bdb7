# kubectl apply -k deploy/k8s -n NAMESPACE   (no namespace is set here)
apiVersion: kustomize.config.k8s.io/v1beta1
kind: Kustomization

labels:
  - pairs:
      app.kubernetes.io/part-of: wvbi
    includeSelectors: false

resources:
  - secret.yaml          # remove once the Secret is created by hand (see secret.yaml)
  - coordinator.yaml
  - workers.yaml

images:
  - name: wvbi
    newName: registry.example.org/wvbi   # where you pushed deploy/container/Containerfile's image
    newTag: "0.1.0"

# Worker count, without editing workers.yaml:
replicas:
  - name: wvbi-worker
    count: 4

# A campaign of your own from a ConfigMap (then uncomment the `campaign` volume and mount in
# coordinator.yaml and point `args` at /etc/wvbi/campaign/campaign.toml). A ConfigMap is flat: the
# campaign's references to other files must be absolute paths (e.g. /opt/wvbi/examples/orwell.toml)
# or names of other keys of the same ConfigMap.
# configMapGenerator:
#   - name: wvbi-campaign
#     files:
#       - campaign.toml=my-campaign.toml
