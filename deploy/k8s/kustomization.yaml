# The API token first (git-ignored; kustomize makes it the Secret smagrip-token):
#   openssl rand -hex 32 > deploy/k8s/token && chmod 600 deploy/k8s/token
#   kubectl apply -k deploy/k8s   (then, with the Prometheus Operator: servicemonitor.yaml)
# Without the file `kubectl apply -k` stops before it changes anything; a re-apply keeps the
# token the file holds (there is no empty Secret in here to overwrite it).
# Each gripper's file is listed under resources (docs/deploy.md: the next gripper).
apiVersion: kustomize.config.k8s.io/v1beta1
kind: Kustomization
namespace: smagrip
resources:
  - namespace.yaml
  - configmap.yaml
  - gripper-g0.yaml
secretGenerator:
  - name: smagrip-token
    files:
      - token
    options:
      labels:
        app.kubernetes.io/name: smagrip
generatorOptions:
  # A stable name: the pods refer to smagrip-token.
  disableNameSuffixHash: true
