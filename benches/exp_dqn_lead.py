#!/usr/bin/env python3
"""EXPERIMENT (commit-then-revert): the DQN with a lead on the reading and/or a duty cap.

    python3 benches/exp_dqn_lead.py LABEL val|acc [SMAGRIP_EXP_LEAD_S=1 SMAGRIP_EXP_LEAD_ALWAYS=1 ...]

val: synth all eight seeds 4-9, lag + delay seeds 3-8 and the robustness corners (tuning);
acc: nominal, all eight seeds 1-3, lag + delay seeds 1-2 (the acceptance plants, reported only).
"""
import json, os, subprocess, sys
from concurrent.futures import ThreadPoolExecutor
ALL = "sensor_lag,actuation_delay,latent_heat,enclosure_heating,fan_dynamics,ambient_drift,radiation,power_dependence"
label, which, *envs = sys.argv[1:]
env = dict(os.environ)
env.update(e.split("=", 1) for e in envs)
if which == "acc":
    plants = [("nominal", [])] + [(f"all8 s{s}", ["--synth-effects", ALL, "--synth-seed", str(s)]) for s in (1, 2, 3)] \
        + [(f"lagdelay s{s}", ["--synth-effects", "sensor_lag,actuation_delay", "--synth-seed", str(s)]) for s in (1, 2)]
else:
    plants = [(f"all8 s{s}", ["--synth-effects", ALL, "--synth-seed", str(s)]) for s in range(4, 10)] \
        + [(f"lagdelay s{s}", ["--synth-effects", "sensor_lag,actuation_delay", "--synth-seed", str(s)]) for s in range(3, 9)] \
        + [("corners", ["--robustness"])]
def run(p):
    name, args = p
    out = subprocess.run(["/work/main/target/release/smagrip", "eval", "--json", "--controller", "dqn", *args],
                         capture_output=True, text=True, env=env)
    if out.returncode:
        return name, None, out.stderr[-400:]
    return name, json.loads(out.stdout), None
with ThreadPoolExecutor(2) as ex:
    results = list(ex.map(run, plants))
ov = []
for name, r, err in results:
    if r is None:
        print(label, name, "ERROR", err); continue
    if "rows" in r:
        print(f"{label:10s} {name:12s} sse {r['mean_sse_below_50_c']:.3f}/{r['mean_sse_50_to_70_c']:.3f} worst ov {r['worst_overshoot_c']:.2f} mae {r['mean_tracking_mae_c']:.2f}"); continue
    s, t = r["summary"], r["tracking"]
    ov += [x["overshoot_c"] for x in r["setpoints"]]
    print(f"{label:10s} {name:12s} sse {s['sse_below_50_c']:.3f}/{s['sse_50_to_70_c']:.3f} ov {s['max_overshoot_c']:.2f} "
          f"settled {t['steps_settled']}/{t['steps']} mae {t['mae_c']:.2f} sw {s['mean_switches_per_min']:.0f}")
ov.sort(); n = len(ov)
if n:
    print(f"{label} POOLED {n} tests: mean {sum(ov)/n:.3f} median {ov[n//2]:.3f} p90 {ov[int(.9*n)]:.3f} max {ov[-1]:.3f} >0.5 {sum(o>0.5 for o in ov)/n:.0%}")
