# One gripper = one pod, pinned to the node its MCU is plugged into. Copy this file per
# gripper, replacing g0 (docs/deploy.md):  sed 's/g0/g1/g' gripper-g0.yaml > gripper-g1.yaml
# and label that node:                     kubectl label node <lab-pc> smagrip.io/gripper-g0=true
#
# A Deployment with replicas 1 and strategy Recreate: never two controllers on one spring,
# not even during a rollout (the old pod is gone, heater off, before the new one starts).
# A StatefulSet would not do better: its pods share one template, so it cannot give pod N the
# node and device of gripper N.
#
# Device mapping: this manifest uses option A (hostPath + privileged), which works on any
# cluster; option B (a device plugin, no privileges) is the better one where one can be
# installed. Both are described in docs/deploy.md.
apiVersion: v1
kind: PersistentVolumeClaim
metadata:
  name: smagrip-g0-data
  namespace: smagrip
  labels: {app.kubernetes.io/name: smagrip, smagrip.io/gripper: g0}
spec:
  accessModes: [ReadWriteOnce]
  resources:
    requests:
      storage: 2Gi      # SQLite: a sample per 0.5 s is ~20 MB per day of regulation
---
apiVersion: apps/v1
kind: Deployment
metadata:
  name: smagrip-g0
  namespace: smagrip
  labels: {app.kubernetes.io/name: smagrip, smagrip.io/gripper: g0}
spec:
  replicas: 1
  strategy:
    type: Recreate
  selector:
    matchLabels: {app.kubernetes.io/name: smagrip, smagrip.io/gripper: g0}
  template:
    metadata:
      labels: {app.kubernetes.io/name: smagrip, smagrip.io/gripper: g0}
      annotations:
        # For Prometheus setups that discover pods by annotation (without the operator's
        # ServiceMonitor in servicemonitor.yaml).
        prometheus.io/scrape: "true"
        prometheus.io/port: "8080"
        prometheus.io/path: /metrics
    spec:
      nodeSelector:
        smagrip.io/gripper-g0: "true"
      # The gripper is wired to one machine: if that node is down the pod must wait for it,
      # not move elsewhere. (No tolerations for not-ready/unreachable beyond the defaults.)
      terminationGracePeriodSeconds: 20   # SIGTERM: heater off, fan on, flush to SQLite
      securityContext:
        fsGroup: 10001                    # the image's smagrip group owns the data volume
        supplementalGroups: [20]          # dialout on Debian hosts: the device's group (check `stat -c %g` on the node)
        fsGroupChangePolicy: OnRootMismatch
        seccompProfile: {type: RuntimeDefault}
      containers:
        - name: smagrip
          image: localhost/smagrip:latest   # push it to your registry and use that name
          imagePullPolicy: IfNotPresent
          args: [serve, --config, /etc/smagrip/smagrip.toml]
          env:
            - name: SMAGRIP_TOKEN
              valueFrom:
                secretKeyRef: {name: smagrip-token, key: token}
            - name: SMAGRIP_LOG_FORMAT
              value: json
          ports:
            - {name: http, containerPort: 8080, protocol: TCP}
          # Liveness and readiness on /healthz, not /readyz: /readyz fails while a fault is
          # latched, and a latched fault must neither restart the pod (which would not fix
          # it) nor take the gripper's API out of the Service (operators need it to inspect
          # and clear the fault). Alert on smagrip_fault_latched instead.
          startupProbe:
            httpGet: {path: /healthz, port: http}
            periodSeconds: 2
            failureThreshold: 30
          livenessProbe:
            httpGet: {path: /healthz, port: http}
            periodSeconds: 10
            timeoutSeconds: 3
            failureThreshold: 3
          readinessProbe:
            httpGet: {path: /healthz, port: http}
            periodSeconds: 5
            timeoutSeconds: 3
          resources:
            requests: {cpu: 100m, memory: 64Mi}
            limits: {memory: 512Mi}       # no CPU limit: CFS throttling would delay ticks
          securityContext:
            # Option A: a hostPath character device is only usable by a privileged container
            # (the runtime's device cgroup denies it otherwise). With a device plugin
            # (option B) set privileged: false and uncomment the resource request below.
            privileged: true
            runAsUser: 10001
            runAsGroup: 10001
            runAsNonRoot: true
            readOnlyRootFilesystem: true
          volumeMounts:
            - {name: data, mountPath: /var/lib/smagrip}
            - {name: config, mountPath: /etc/smagrip, readOnly: true}
            - {name: mcu, mountPath: /dev/ttyMCU}
            - {name: tmp, mountPath: /tmp}
          # Option B, e.g. squat/generic-device-plugin advertising the node's /dev/smagrip-*:
          # resources:
          #   limits: {squat.ai/smagrip: 1}
      volumes:
        - name: data
          persistentVolumeClaim: {claimName: smagrip-g0-data}
        - name: config
          configMap: {name: smagrip-config}
        - name: mcu
          hostPath:
            path: /dev/smagrip-0          # the node's udev link (deploy/systemd/99-smagrip.rules)
            type: CharDevice
        - name: tmp
          emptyDir: {medium: Memory, sizeLimit: 16Mi}
---
apiVersion: v1
kind: Service
metadata:
  name: smagrip-g0
  namespace: smagrip
  labels: {app.kubernetes.io/name: smagrip, smagrip.io/gripper: g0}
spec:
  selector: {app.kubernetes.io/name: smagrip, smagrip.io/gripper: g0}
  ports:
    - {name: http, port: 8080, targetPort: http, protocol: TCP}
