# Alert rules for smagrip. Checked by `promtool check rules` and unit-tested by
# `promtool test rules alerts.test.yml` (.ci/container.sh): every alert below fires there on
# synthetic series. Thresholds assume the default configuration (docs/api.md): setpoints
# 30-75 °C, safety.max_temp_c = 80 °C (the supervisor's hard limit, which latches the safe
# state), control period 0.5 s. Change them together with the daemon's configuration.
groups:
  - name: smagrip
    rules:
      - alert: SmagripDown
        expr: up{job="smagrip"} == 0
        for: 1m
        labels:
          severity: critical
        annotations:
          summary: "smagrip {{ $labels.instance }} is not answering scrapes"
          description: "Prometheus could not scrape {{ $labels.instance }} for 1 minute. The MCU's dead-man switches the heater off within 1 s of the host going silent, but nothing regulates or records the spring."

      # The spring is near the supervisor's 80 °C hard limit: above every allowed setpoint
      # (max 75 °C) by 3 °C. Fires before the trip, which SmagripFaultLatched then reports.
      - alert: SmagripOverTemperature
        expr: smagrip_temperature_celsius > 78
        for: 10s
        labels:
          severity: critical
        annotations:
          summary: "{{ $labels.instance }}: spring {{ $labels.spring }} at {{ $value | printf \"%.1f\" }} °C"
          description: "The measured spring temperature has been above 78 °C for 10 s (hard limit 80 °C, highest setpoint 75 °C). Check the fan and the heater driver; the supervisor latches the safe state at 80 °C."

      # Regulation lost while a setpoint is active (setpoint is NaN while idle, and comparisons
      # with NaN are false, so idle never fires).
      - alert: SmagripTemperatureAboveSetpoint
        expr: smagrip_temperature_celsius - smagrip_setpoint_celsius > 5
        for: 2m
        labels:
          severity: warning
        annotations:
          summary: "{{ $labels.instance }}: spring {{ $labels.spring }} {{ $value | printf \"%.1f\" }} °C above the setpoint"
          description: "The spring has been more than 5 °C above its setpoint for 2 minutes: the controller is not regulating (cooling too weak, ambient too hot, or a plant/model mismatch)."

      - alert: SmagripFaultLatched
        expr: smagrip_fault_latched == 1
        for: 15s
        labels:
          severity: critical
        annotations:
          summary: "{{ $labels.instance }}: a fault holds spring {{ $labels.spring }} in the safe state"
          description: "The safety supervisor latched a fault (heater off, fan on) and regulation is stopped until someone clears it with POST /api/v1/faults/clear. GET /api/v1/status lists the active faults; smagrip_faults_total{kind} counts them."

      # A fault that was latched and cleared between scrapes still leaves its count.
      - alert: SmagripFaultRecorded
        expr: increase(smagrip_faults_total[10m]) > 0
        labels:
          severity: warning
        annotations:
          summary: "{{ $labels.instance }}: {{ $labels.kind }} fault of spring {{ $labels.spring }} in the last 10 minutes"
          description: "The safety supervisor latched a {{ $labels.kind }} fault within the last 10 minutes (it may already be cleared)."

      # Overruns: ticks that started or finished more than one control period late. A few per
      # hour on a loaded PC are harmless at a 0.5 s period; a steady stream means the control
      # thread is starved (no SCHED_FIFO, CPU contention, slow inference).
      - alert: SmagripControlLoopOverruns
        expr: increase(smagrip_control_tick_overruns_total[5m]) > 5
        for: 5m
        labels:
          severity: warning
        annotations:
          summary: "{{ $labels.instance }}: {{ $value | printf \"%.0f\" }} control-loop overruns in 5 minutes"
          description: "More than 5 control ticks per 5 minutes have been over a period late, for 5 minutes. Check smagrip_control_tick_lateness_seconds, the CPU load and whether the log says the control thread runs under SCHED_FIFO."

      # Only meaningful with the serial backend: smagrip_serial_connected is 0 in simulation.
      - alert: SmagripSerialDisconnected
        expr: smagrip_serial_connected == 0 and on(job, instance) smagrip_info{backend="serial"} == 1
        for: 10s
        labels:
          severity: critical
        annotations:
          summary: "{{ $labels.instance }}: MCU link down"
          description: "The serial link to the gripper's MCU has been down for 10 s (USB unplugged, board reset or powered off). The daemon latched a backend fault and reopens the link with backoff; after it is back, POST /api/v1/faults/clear resumes regulation."

      # The database refuses writes (disk full, I/O error): recordings are being kept in memory
      # for a while, then dropped. The control loop is unaffected.
      - alert: SmagripStoreFailing
        expr: smagrip_store_healthy == 0
        for: 30s
        labels:
          severity: critical
        annotations:
          summary: "{{ $labels.instance }}: database writes failing"
          description: "The daemon's SQLite database has refused writes for 30 s (disk full, I/O error, store_max_bytes reached). Regulation goes on; recordings are retried for about an hour, then dropped (smagrip_samples_dropped_total). GET /readyz names the error; free space in data_dir."

      # Recording rows lost: the database could not take them, or the recorder's queue was full.
      - alert: SmagripRecordingRowsDropped
        expr: increase(smagrip_samples_dropped_total[10m]) + increase(smagrip_recording_rows_dropped_total[10m]) > 0
        labels:
          severity: warning
        annotations:
          summary: "{{ $labels.instance }}: {{ $value | printf \"%.0f\" }} recording rows lost in 10 minutes"
          description: "Rows of a run's recording were dropped: smagrip_samples_dropped_total counts rows the database could not store, smagrip_recording_rows_dropped_total rows the control loop could not hand to the recorder. The run's CSV has gaps."
