# Unit tests of alerts.yml: `promtool test rules alerts.test.yml` (.ci/container.sh).
# Each alert fires on synthetic series shaped like the daemon's, and stays silent on the
# normal case next to it. Series notation: 'a+bxN' = a, a+b, … N more samples, '_' = missing.
rule_files:
  - alerts.yml

evaluation_interval: 5s

tests:
  # Scrapes fail for longer than 1 minute.
  - name: SmagripDown
    interval: 5s
    input_series:
      - series: 'up{job="smagrip", instance="smagrip:8080", gripper="sim-0"}'
        values: '1x5 0x30'
    alert_rule_test:
      - eval_time: 1m
        alertname: SmagripDown
        exp_alerts: []
      - eval_time: 2m
        alertname: SmagripDown
        exp_alerts:
          - exp_labels: {severity: critical, job: smagrip, instance: "smagrip:8080", gripper: sim-0}
            exp_annotations:
              summary: "smagrip smagrip:8080 is not answering scrapes"
              description: "Prometheus could not scrape smagrip:8080 for 1 minute. The MCU's dead-man switches the heater off within 1 s of the host going silent, but nothing regulates or records the spring."

  # 77 °C is fine; 79 °C for more than 10 s fires.
  - name: SmagripOverTemperature
    interval: 5s
    input_series:
      - series: 'smagrip_temperature_celsius{job="smagrip", instance="smagrip:8080", spring="left"}'
        values: '77x6 79x6'
      - series: 'smagrip_temperature_celsius{job="smagrip", instance="smagrip:8080", spring="right"}'
        values: '60x12'
    alert_rule_test:
      - eval_time: 30s
        alertname: SmagripOverTemperature
        exp_alerts: []
      - eval_time: 40s
        alertname: SmagripOverTemperature
        exp_alerts: []
      - eval_time: 50s
        alertname: SmagripOverTemperature
        exp_alerts:
          - exp_labels: {severity: critical, job: smagrip, instance: "smagrip:8080", spring: left}
            exp_annotations:
              summary: "smagrip:8080: spring left at 79.0 °C"
              description: "The measured spring temperature has been above 78 °C for 10 s (hard limit 80 °C, highest setpoint 75 °C). Check the fan and the heater driver; the supervisor latches the safe state at 80 °C."

  # 8 °C above a 50 °C setpoint for over 2 minutes fires; idle (setpoint NaN) at 60 °C does not.
  - name: SmagripTemperatureAboveSetpoint
    interval: 15s
    input_series:
      - series: 'smagrip_temperature_celsius{job="smagrip", instance="a:8080", spring="default"}'
        values: '51x3 58x12'
      - series: 'smagrip_setpoint_celsius{job="smagrip", instance="a:8080", spring="default"}'
        values: '50x15'
      - series: 'smagrip_temperature_celsius{job="smagrip", instance="idle:8080", spring="default"}'
        values: '60x15'
      - series: 'smagrip_setpoint_celsius{job="smagrip", instance="idle:8080", spring="default"}'
        values: 'NaN NaN NaN NaN NaN NaN NaN NaN NaN NaN NaN NaN NaN NaN NaN NaN'
    alert_rule_test:
      - eval_time: 2m
        alertname: SmagripTemperatureAboveSetpoint
        exp_alerts: []
      - eval_time: 3m
        alertname: SmagripTemperatureAboveSetpoint
        exp_alerts:
          - exp_labels: {severity: warning, job: smagrip, instance: "a:8080", spring: default}
            exp_annotations:
              summary: "a:8080: spring default 8.0 °C above the setpoint"
              description: "The spring has been more than 5 °C above its setpoint for 2 minutes: the controller is not regulating (cooling too weak, ambient too hot, or a plant/model mismatch)."

  # A fault latched for longer than 15 s; a momentary one only leaves its count.
  - name: SmagripFaultLatched and SmagripFaultRecorded
    interval: 5s
    input_series:
      - series: 'smagrip_fault_latched{job="smagrip", instance="smagrip:8080", spring="right"}'
        values: '0x4 1x10'
      - series: 'smagrip_faults_total{job="smagrip", instance="smagrip:8080", spring="right", kind="over_temperature"}'
        values: '0x4 1x10'
      - series: 'smagrip_faults_total{job="smagrip", instance="smagrip:8080", spring="right", kind="sensor_stuck"}'
        values: '0x14'
    alert_rule_test:
      - eval_time: 15s
        alertname: SmagripFaultLatched
        exp_alerts: []
      - eval_time: 25s
        alertname: SmagripFaultLatched
        exp_alerts: []
      - eval_time: 45s
        alertname: SmagripFaultLatched
        exp_alerts:
          - exp_labels: {severity: critical, job: smagrip, instance: "smagrip:8080", spring: right}
            exp_annotations:
              summary: "smagrip:8080: a fault holds spring right in the safe state"
              description: "The safety supervisor latched a fault (heater off, fan on) and regulation is stopped until someone clears it with POST /api/v1/faults/clear. GET /api/v1/status lists the active faults; smagrip_faults_total{kind} counts them."
      - eval_time: 15s
        alertname: SmagripFaultRecorded
        exp_alerts: []
      - eval_time: 30s
        alertname: SmagripFaultRecorded
        exp_alerts:
          - exp_labels: {severity: warning, job: smagrip, instance: "smagrip:8080", spring: right, kind: over_temperature}
            exp_annotations:
              summary: "smagrip:8080: over_temperature fault of spring right in the last 10 minutes"
              description: "The safety supervisor latched a over_temperature fault within the last 10 minutes (it may already be cleared)."

  # One overrun every 10 s (30 per 5 minutes) for 10 minutes fires; the healthy loop, with a
  # single overrun, does not.
  - name: SmagripControlLoopOverruns
    interval: 10s
    input_series:
      - series: 'smagrip_control_tick_overruns_total{job="smagrip", instance="busy:8080"}'
        values: '0+1x60'
      - series: 'smagrip_control_tick_overruns_total{job="smagrip", instance="ok:8080"}'
        values: '0x30 1x30'
    alert_rule_test:
      - eval_time: 5m
        alertname: SmagripControlLoopOverruns
        exp_alerts: []
      - eval_time: 10m
        alertname: SmagripControlLoopOverruns
        exp_alerts:
          - exp_labels: {severity: warning, job: smagrip, instance: "busy:8080"}
            exp_annotations:
              summary: "busy:8080: 30 control-loop overruns in 5 minutes"
              description: "More than 5 control ticks per 5 minutes have been over a period late, for 5 minutes. Check smagrip_control_tick_lateness_seconds, the CPU load and whether the log says the control thread runs under SCHED_FIFO."

  # The serial gripper loses its MCU; the simulated one (serial_connected always 0) never fires.
  - name: SmagripSerialDisconnected
    interval: 5s
    input_series:
      - series: 'smagrip_serial_connected{job="smagrip", instance="lab:8080"}'
        values: '1x4 0x10'
      - series: 'smagrip_info{job="smagrip", instance="lab:8080", backend="serial", controller="dqn", inference_backend="onnxruntime"}'
        values: '1x14'
      - series: 'smagrip_serial_connected{job="smagrip", instance="sim:8080"}'
        values: '0x14'
      - series: 'smagrip_info{job="smagrip", instance="sim:8080", backend="sim", controller="dqn", inference_backend="onnxruntime"}'
        values: '1x14'
    alert_rule_test:
      - eval_time: 25s
        alertname: SmagripSerialDisconnected
        exp_alerts: []
      - eval_time: 40s
        alertname: SmagripSerialDisconnected
        exp_alerts:
          - exp_labels: {severity: critical, job: smagrip, instance: "lab:8080"}
            exp_annotations:
              summary: "lab:8080: MCU link down"
              description: "The serial link to the gripper's MCU has been down for 10 s (USB unplugged, board reset or powered off). The daemon latched a backend fault and reopens the link with backoff; after it is back, POST /api/v1/faults/clear resumes regulation."

  # The store fails for more than 30 s; a single failed write that recovers does not fire.
  - name: SmagripStoreFailing
    interval: 5s
    input_series:
      - series: 'smagrip_store_healthy{job="smagrip", instance="full:8080"}'
        values: '1x4 0x12'
      - series: 'smagrip_store_healthy{job="smagrip", instance="blip:8080"}'
        values: '1x4 0 1x11'
    alert_rule_test:
      - eval_time: 40s
        alertname: SmagripStoreFailing
        exp_alerts: []
      - eval_time: 60s
        alertname: SmagripStoreFailing
        exp_alerts:
          - exp_labels: {severity: critical, job: smagrip, instance: "full:8080"}
            exp_annotations:
              summary: "full:8080: database writes failing"
              description: "The daemon's SQLite database has refused writes for 30 s (disk full, I/O error, store_max_bytes reached). Regulation goes on; recordings are retried for about an hour, then dropped (smagrip_samples_dropped_total). GET /readyz names the error; free space in data_dir."

  # Dropped rows fire at once; counters that do not move do not.
  - name: SmagripRecordingRowsDropped
    interval: 1m
    input_series:
      - series: 'smagrip_samples_dropped_total{job="smagrip", instance="lossy:8080"}'
        values: '0 0 0 40 40'
      - series: 'smagrip_recording_rows_dropped_total{job="smagrip", instance="lossy:8080"}'
        values: '0 0 0 0 0'
      - series: 'smagrip_samples_dropped_total{job="smagrip", instance="fine:8080"}'
        values: '0 0 0 0 0'
      - series: 'smagrip_recording_rows_dropped_total{job="smagrip", instance="fine:8080"}'
        values: '0 0 0 0 0'
    alert_rule_test:
      - eval_time: 2m
        alertname: SmagripRecordingRowsDropped
        exp_alerts: []
      - eval_time: 4m
        alertname: SmagripRecordingRowsDropped
        exp_alerts:
          - exp_labels: {severity: warning, job: smagrip, instance: "lossy:8080"}
            exp_annotations:
              summary: "lossy:8080: 40 recording rows lost in 10 minutes"
              description: "Rows of a run's recording were dropped: smagrip_samples_dropped_total counts rows the database could not store, smagrip_recording_rows_dropped_total rows the control loop could not hand to the recorder. The run's CSV has gaps."
