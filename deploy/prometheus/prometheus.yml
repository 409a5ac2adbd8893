# Prometheus for smagrip (deploy/docker-compose.yml mounts this at /etc/prometheus/prometheus.yml).
# Checked by `promtool check config` in .ci/container.sh.
global:
  # The control period is 0.5 s and the window metrics (steady-state error, switching rate) are
  # rolling over metrics_window_s = 60 s: a 5 s scrape keeps temperature traces readable
  # without loading anything (one scrape is a few KB).
  scrape_interval: 5s
  scrape_timeout: 4s
  evaluation_interval: 5s
  external_labels:
    lab: smagrip-lab   # rename per site; shows up on every alert

rule_files:
  - alerts.yml   # relative to this file: compose mounts deploy/prometheus/ at /etc/prometheus

# No Alertmanager in the compose stack: alerts show in Prometheus' /alerts page and in
# Grafana. With one, uncomment and point it there.
# alerting:
#   alertmanagers:
#     - static_configs:
#         - targets: ["alertmanager:9093"]

scrape_configs:
  - job_name: smagrip
    # GET /metrics is a read: open without the API token (docs/api.md).
    metrics_path: /metrics
    static_configs:
      # One target per gripper; `gripper` names it on every series and alert.
      - targets: ["smagrip:8080"]
        labels:
          gripper: sim-0

  - job_name: prometheus
    static_configs:
      - targets: ["localhost:9090"]
