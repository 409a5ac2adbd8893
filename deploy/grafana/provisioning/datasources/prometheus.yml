# Grafana datasource provisioning: the compose stack's Prometheus.
apiVersion: 1
datasources:
  - name: Prometheus
    uid: smagrip-prometheus   # the dashboard refers to this uid
    type: prometheus
    access: proxy
    url: http://prometheus:9090
    isDefault: true
    editable: false
    jsonData:
      timeInterval: 5s        # = scrape_interval in deploy/prometheus/prometheus.yml
