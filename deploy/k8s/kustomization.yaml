# kubectl apply -k deploy/k8s   (then, with the Prometheus Operator: servicemonitor.yaml)
apiVersion: kustomize.config.k8s.io/v1beta1
kind: Kustomization
resources:
  - namespace.yaml
  - secret.yaml
  - configmap.yaml
  - gripper-g0.yaml
