# The daemon's configuration for a gripper on hardware (ServeConfig, docs/api.md), shared by
# every gripper's pod; per-gripper differences go in the pod's env (SMAGRIP_*), which override
# this file.
apiVersion: v1
kind: ConfigMap
metadata:
  name: smagrip-config
  namespace: smagrip
  labels:
    app.kubernetes.io/name: smagrip
data:
  smagrip.toml: |
    listen = "0.0.0.0:8080"
    data_dir = "/var/lib/smagrip"
    backend = "serial"
    serial_port = "/dev/ttyMCU"      # where the pod sees the gripper's device (gripper-*.yaml)
    serial_baud = 115200
    serial_protocol = "framed"
    grasp_verdicts = "observer"      # on hardware only an observer can judge a grasp
    controller = "dqn"
    # Host names the dashboard is reached by besides IP addresses and localhost (an Ingress
    # host, the Service's DNS name); anything else is refused as a possible DNS rebinding
    # (docs/api.md, Security). Probes and /metrics answer under any name.
    allowed_hosts = []
    # SCHED_FIFO needs CAP_SYS_NICE or RLIMIT_RTPRIO, neither of which a non-root pod gets
    # (docs/deploy.md); the loop then runs under the normal scheduler and says so in its log.
    realtime_priority = 10

    [safety]
    max_temp_c = 80.0
