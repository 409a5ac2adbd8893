# Grafana dashboard provisioning: every JSON file in /var/lib/grafana/dashboards
# (deploy/grafana/dashboards/ in the compose stack).
apiVersion: 1
providers:
  - name: smagrip
    folder: smagrip
    type: file
    disableDeletion: true
    allowUiUpdates: false
    options:
      path: /var/lib/grafana/dashboards
