#!/usr/bin/env python3
"""How the DQN's reference path changes the grasp procedure's 1 °C steps.

Plays the setpoints of a grasp (35 °C for 150 s, then 36, 37, ... 45 °C, 60 s each) with
`smagrip run --lockstep --schedule` and prints, per step, the time until five consecutive
samples are within ±0.5 °C of the new setpoint (the grasp procedure's own settled test,
src/grasp/procedure.rs) and the step's overshoot, for each controller config given.

    python3 benches/grasp_steps.py [--bin target/release/smagrip] [--plant FILE] CONFIG...
    python3 benches/grasp_steps.py models/dqn-no-reference.toml none

`none` is the default controller config.
"""
import csv
import os
import subprocess
import sys
import tempfile

SETTLED_SAMPLES, BAND_C = 5, 0.5


def schedule():
    steps = [(35.0, 150.0)] + [(float(t), 60.0) for t in range(36, 46)]
    return "".join(f"[[step]]\nsetpoint_c = {sp}\nduration_s = {d}\n\n" for sp, d in steps)


def per_step(path):
    """(seconds to settled or None, overshoot °C) for every step after the first."""
    out, prev = [], None
    for row in csv.DictReader(open(path)):
        sp, temp_c, t_s = float(row["setpoint_c"]), float(row["temp_c"]), float(row["t_s"])
        if sp != prev:
            out.append([None, 0.0, t_s, 0])
            prev = sp
        step = out[-1]
        step[1] = max(step[1], temp_c - sp)
        if step[0] is None:
            step[3] = step[3] + 1 if abs(temp_c - sp) <= BAND_C else 0
            if step[3] >= SETTLED_SAMPLES:
                step[0] = t_s - step[2]
    return [(s[0], s[1]) for s in out[1:]]


def main(argv):
    binary, plant = "target/release/smagrip", []
    while argv[:1] in (["--bin"], ["--plant"]):
        if argv[0] == "--bin":
            binary = argv[1]
        else:
            plant = ["--plant", argv[1]]
        argv = argv[2:]
    with tempfile.TemporaryDirectory() as d:
        sched = os.path.join(d, "grasp.toml")
        open(sched, "w").write(schedule())
        for cfg in argv or ["none"]:
            rec = os.path.join(d, "run.csv")
            extra = [] if cfg == "none" else ["--controller-config", cfg]
            subprocess.run([binary, "run", "--lockstep", "--schedule", sched, "--record", rec,
                            *plant, *extra], check=True, capture_output=True)
            steps = per_step(rec)
            times = [t for t, _ in steps if t is not None]
            print(f"{cfg}: settled {len(times)}/{len(steps)} steps, "
                  f"{min(times):.1f}-{max(times):.1f} s (median {sorted(times)[len(times) // 2]:.1f}); "
                  f"worst overshoot {max(o for _, o in steps):.2f} °C")


if __name__ == "__main__":
    main(sys.argv[1:])
