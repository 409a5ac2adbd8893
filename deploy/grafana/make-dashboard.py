#!/usr/bin/env python3
"""Writes deploy/grafana/dashboards/smagrip.json, the provisioned Grafana dashboard.

Edit the panels here, not in the JSON: `python3 deploy/grafana/make-dashboard.py` rewrites it,
`--check` (.ci/container.sh) fails when the committed JSON differs from what this makes. Every
query is also run against a live Prometheus scraping the container in CI.
"""
import json
import pathlib
import sys

OUT = pathlib.Path(__file__).resolve().parent / "dashboards" / "smagrip.json"
DS = {"type": "prometheus", "uid": "smagrip-prometheus"}
SEL = 'instance=~"$instance"'
panels = []
pid = 0
def panel(kind, title, targets, x, y, w, h, unit=None, desc=None, **extra):
    global pid
    pid += 1
    p = {"id": pid, "type": kind, "title": title, "datasource": DS,
         "gridPos": {"x": x, "y": y, "w": w, "h": h},
         "targets": [dict(datasource=DS, refId=chr(65 + i), **t) for i, t in enumerate(targets)],
         "fieldConfig": {"defaults": {}, "overrides": []}, "options": {}}
    if unit: p["fieldConfig"]["defaults"]["unit"] = unit
    if desc: p["description"] = desc
    for k, v in extra.items():
        if k == "defaults": p["fieldConfig"]["defaults"].update(v)
        elif k == "overrides": p["fieldConfig"]["overrides"] = v
        else: p[k] = v
    panels.append(p)
    return p
def row(title, y):
    global pid
    pid += 1
    panels.append({"id": pid, "type": "row", "title": title, "collapsed": False,
                   "gridPos": {"x": 0, "y": y, "w": 24, "h": 1}, "panels": []})
def t(expr, legend):
    return {"expr": expr, "legendFormat": legend}
ts_line = {"custom": {"drawStyle": "line", "lineWidth": 2, "fillOpacity": 0, "spanNulls": False, "showPoints": "never"}}
legend = {"legend": {"displayMode": "list", "placement": "bottom", "showLegend": True},
          "tooltip": {"mode": "multi", "sort": "none"}}
def override(name, props):
    return {"matcher": {"id": "byName", "options": name}, "properties": [{"id": k, "value": v} for k, v in props.items()]}

y = 0
row("Now", y); y += 1
stat_opts = {"reduceOptions": {"calcs": ["lastNotNull"], "fields": "", "values": False},
             "colorMode": "value", "graphMode": "area", "textMode": "auto", "justifyMode": "auto", "orientation": "auto"}
panel("stat", "Temperature", [t(f"smagrip_temperature_celsius{{{SEL}}}", "{{instance}} {{spring}}")], 0, y, 4, 4, "celsius",
      options=stat_opts, defaults={"decimals": 1, "thresholds": {"mode": "absolute", "steps": [
          {"color": "blue", "value": None}, {"color": "green", "value": 30}, {"color": "orange", "value": 75}, {"color": "red", "value": 78}]}})
panel("stat", "Setpoint", [t(f"smagrip_setpoint_celsius{{{SEL}}}", "{{instance}} {{spring}}")], 4, y, 4, 4, "celsius",
      desc="NaN (shown as no value) while idle.", options=stat_opts, defaults={"decimals": 1, "noValue": "idle"})
panel("stat", "Fault latched", [t(f"smagrip_fault_latched{{{SEL}}}", "{{instance}} {{spring}}")], 8, y, 4, 4,
      desc="1 while the safety supervisor holds the safe state (heater off, fan on); POST /api/v1/faults/clear after fixing the cause.",
      options=dict(stat_opts, colorMode="background", graphMode="none"),
      defaults={"mappings": [{"type": "value", "options": {"0": {"text": "OK", "color": "green"}, "1": {"text": "FAULT", "color": "red"}}}],
                "thresholds": {"mode": "absolute", "steps": [{"color": "green", "value": None}, {"color": "red", "value": 1}]}})
panel("stat", "Heater duty", [t(f"smagrip_heater_duty_ratio{{{SEL}}}", "{{instance}}")], 12, y, 4, 4, "percentunit",
      options=stat_opts, defaults={"min": 0, "max": 1})
panel("stat", "Fan", [t(f"smagrip_fan_on{{{SEL}}}", "{{instance}} {{spring}}")], 16, y, 2, 4, options=dict(stat_opts, graphMode="none"),
      defaults={"mappings": [{"type": "value", "options": {"0": {"text": "off"}, "1": {"text": "ON", "color": "blue"}}}]})
panel("table", "Controller", [dict(t(f"smagrip_info{{{SEL}}}", ""), format="table", instant=True)], 18, y, 6, 4,
      desc="smagrip_info: controller, inference backend and plant backend in use.",
      transformations=[{"id": "organize", "options": {"excludeByName": {"Time": True, "Value": True, "__name__": True, "job": True}}}])
y += 4

row("Regulation", y); y += 1
panel("timeseries", "Temperature and setpoint", [
    t(f"smagrip_temperature_celsius{{{SEL}}}", "temperature {{instance}} {{spring}}"),
    t(f"smagrip_setpoint_celsius{{{SEL}}}", "setpoint {{instance}} {{spring}}"),
], 0, y, 16, 9, "celsius", options=legend, defaults=dict(ts_line, decimals=1),
    overrides=[{"matcher": {"id": "byRegexp", "options": "setpoint.*"},
                "properties": [{"id": "custom.lineStyle", "value": {"fill": "dash", "dash": [10, 6]}}]}])
panel("timeseries", "Heater duty and fan", [
    t(f"smagrip_heater_duty_ratio{{{SEL}}}", "duty {{instance}} {{spring}}"),
    t(f"smagrip_fan_on{{{SEL}}}", "fan {{instance}} {{spring}}"),
], 16, y, 8, 9, "percentunit", options=legend,
    defaults={"min": 0, "max": 1, "custom": {"drawStyle": "line", "lineInterpolation": "stepAfter", "fillOpacity": 20, "showPoints": "never"}})
y += 9
panel("timeseries", "Steady-state error", [t(f"smagrip_steady_state_error_celsius{{{SEL}}}", "{{instance}} {{spring}}")], 0, y, 8, 8, "celsius",
      desc="|mean(T) - setpoint| over metrics_window_s (60 s) once the setpoint has been constant that long; NaN otherwise. Threshold line: the paper's ±0.5 °C goal band.",
      options=legend, defaults=dict(ts_line, decimals=2, thresholds={"mode": "absolute", "steps": [{"color": "green", "value": None}, {"color": "red", "value": 0.5}]},
                                    custom=dict(ts_line["custom"], thresholdsStyle={"mode": "dashed"})))
panel("timeseries", "Action switching rate", [t(f"60 * rate(smagrip_action_switches_total{{{SEL}}}[1m])", "{{instance}} {{spring}}")], 8, y, 8, 8, "short",
      desc="Action changes per minute: 60 x the rate of smagrip_action_switches_total over 1 min (actuator wear; the paper compares controllers by it).",
      options=legend, defaults=ts_line)
panel("timeseries", "Actions (share of control periods)", [
    t(f"sum by (action) (rate(smagrip_actions_total{{{SEL}}}[$__rate_interval]))", "{{action}}")], 16, y, 8, 8, "percentunit",
    desc="Actions 0-10 = PWM 0-100 % in 10 % steps, 11 = fan on.", options=legend,
    defaults={"custom": {"drawStyle": "line", "stacking": {"mode": "percent", "group": "A"}, "fillOpacity": 60, "lineWidth": 0, "showPoints": "never"}})
y += 8

row("Control loop timing", y); y += 1
q = lambda h, p: f"histogram_quantile({p}, sum by (le, instance) (rate({h}_bucket{{{SEL}}}[$__rate_interval])))"
panel("timeseries", "Tick compute time", [t(q("smagrip_control_tick_duration_seconds", 0.5), "p50 {{instance}}"),
                                           t(q("smagrip_control_tick_duration_seconds", 0.99), "p99 {{instance}}")],
      0, y, 6, 8, "s", options=legend, defaults=ts_line)
panel("timeseries", "Tick lateness", [t(q("smagrip_control_tick_lateness_seconds", 0.5), "p50 {{instance}}"),
                                       t(q("smagrip_control_tick_lateness_seconds", 0.99), "p99 {{instance}}")],
      6, y, 6, 8, "s", desc="How late a tick started against its schedule.", options=legend, defaults=ts_line)
panel("timeseries", "DQN inference time", [t(q("smagrip_inference_duration_seconds", 0.5), "p50 {{instance}}"),
                                            t(q("smagrip_inference_duration_seconds", 0.99), "p99 {{instance}}")],
      12, y, 6, 8, "s", options=legend, defaults=ts_line)
panel("timeseries", "Overruns and skipped periods (per 5 min)",
      [t(f"increase(smagrip_control_tick_overruns_total{{{SEL}}}[5m])", "{{instance}} overruns"),
       t(f"increase(smagrip_control_ticks_skipped_total{{{SEL}}}[5m])", "{{instance}} skipped periods")],
      18, y, 6, 8, "short", desc="Ticks more than one control period late (alert SmagripControlLoopOverruns: > 5 per 5 min), and periods with no tick at all (no sample, no recording row).",
      options=legend, defaults={"custom": {"drawStyle": "bars", "fillOpacity": 80, "showPoints": "never"}})
y += 8

row("Faults and links", y); y += 1
panel("timeseries", "Faults by kind", [t(f"sum by (kind) (increase(smagrip_faults_total{{{SEL}}}[$__rate_interval])) > 0", "{{kind}}")],
      0, y, 8, 8, "short", desc="Faults latched by the safety supervisor (src/safety.rs).", options=legend,
      defaults={"custom": {"drawStyle": "bars", "fillOpacity": 80, "showPoints": "never"}})
panel("state-timeline", "Fault latched", [t(f"smagrip_fault_latched{{{SEL}}}", "{{instance}} {{spring}}")], 8, y, 8, 8,
      options={"showValue": "never", "mergeValues": True, "rowHeight": 0.8},
      defaults={"mappings": [{"type": "value", "options": {"0": {"text": "ok", "color": "green"}, "1": {"text": "fault", "color": "red"}}}]})
panel("timeseries", "Serial link (serial backend)", [
    t(f"smagrip_serial_connected{{{SEL}}} and on(instance) smagrip_info{{backend=\"serial\"}}", "connected {{instance}}"),
    t(f"sum by (result, instance) (rate(smagrip_serial_frames_total{{{SEL},result!=\"ok\"}}[$__rate_interval]))", "{{result}} {{instance}}"),
    t(f"rate(smagrip_serial_reconnects_total{{{SEL}}}[$__rate_interval])", "reconnects {{instance}}"),
], 16, y, 8, 8, "short", desc="Empty in simulation. connected = 1 while the MCU link is up; the others are per second.", options=legend, defaults=ts_line)
y += 8
panel("timeseries", "WebSocket clients and lost telemetry", [
    t(f"smagrip_websocket_clients{{{SEL}}}", "ws clients {{instance}}"),
    t(f"increase(smagrip_telemetry_samples_lost_total{{{SEL}}}[$__rate_interval])", "samples lost {{instance}}"),
], 0, y, 12, 6, "short", options=legend, defaults=ts_line)
panel("timeseries", "Grasp jobs finished", [
    t(f"sum by (outcome) (increase(smagrip_grasp_jobs_total{{{SEL}}}[$__rate_interval])) > 0", "{{outcome}}")],
    12, y, 12, 6, "short", options=legend, defaults={"custom": {"drawStyle": "bars", "fillOpacity": 80, "showPoints": "never"}})

dash = {
    "uid": "smagrip", "title": "smagrip", "description": "SMA spring temperature control: regulation, loop timing, faults (metrics: docs/api.md).",
    "tags": ["smagrip"], "timezone": "browser", "editable": False, "graphTooltip": 1,
    "refresh": "5s", "time": {"from": "now-15m", "to": "now"}, "schemaVersion": 39, "version": 1,
    "templating": {"list": [{
        "name": "instance", "label": "gripper", "type": "query", "datasource": DS,
        "query": {"query": "label_values(smagrip_info, instance)", "refId": "instance"},
        "definition": "label_values(smagrip_info, instance)", "refresh": 2,
        "includeAll": True, "multi": True, "allValue": ".*",
        "current": {"selected": True, "text": ["All"], "value": ["$__all"]}, "sort": 1}]},
    "annotations": {"list": [{"builtIn": 1, "datasource": {"type": "grafana", "uid": "-- Grafana --"}, "enable": True, "hide": True,
                              "iconColor": "rgba(0, 211, 255, 1)", "name": "Annotations & Alerts", "type": "dashboard"}]},
    "panels": panels,
}
text = json.dumps(dash, indent=2, ensure_ascii=False) + "\n"
if sys.argv[1:] == ["--check"]:
    if OUT.read_text() != text:
        sys.exit(f"{OUT} is not what make-dashboard.py makes: run it and commit the result")
else:
    OUT.write_text(text)
