# Prometheus Operator: scrape every gripper's Service (label app.kubernetes.io/name=smagrip).
# Needs the operator's CRDs, so it is not in kustomization.yaml:
#   kubectl apply -f deploy/k8s/servicemonitor.yaml
# Without the operator, the pods' prometheus.io/* annotations serve annotation-based discovery.
# The alert rules: deploy/prometheus/alerts.yml (wrap them in a PrometheusRule, or load the
# file into your Prometheus).
apiVersion: monitoring.coreos.com/v1
kind: ServiceMonitor
metadata:
  name: smagrip
  namespace: smagrip
  labels:
    app.kubernetes.io/name: smagrip
spec:
  selector:
    matchLabels:
      app.kubernetes.io/name: smagrip
  namespaceSelector:
    matchNames: [smagrip]
  endpoints:
    - port: http
      path: /metrics
      interval: 5s
      scrapeTimeout: 4s
  targetLabels:
    - smagrip.io/gripper
