#!/usr/bin/env python3
"""How the DQN's reference path changes the grasp procedure's 1 °C steps.

Plays the setpoints of a grasp (35 °C for 150 s, then 36, 37, ... 45 °C, 60 s each) with
`smagrip run --lockstep --schedule` and prints, for each controller config given, one line:
how many of the ten 1 °C steps settled (five consecutive samples within ±0.5 °C of the new
setpoint, the grasp procedure's own test, src/grasp/procedure.rs), the range and median of the
time that took (a step that never settles counts as its full 60 s in the median), and the worst
overshoot of any step.

    python3 benches/grasp_steps.py [--bin target/release/smagrip] [--plant FILE] CONFIG...
    python3 benches/grasp_steps.py models/dqn-no-reference.toml none

`none` is the default controller config.
"""
import csv
import os
import statistics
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
    with open(path) as f:
        rows = list(csv.DictReader(f))
    for row in rows:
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
        if len(argv) < 2:
            sys.exit(f"{argv[0]} needs a value")
        if argv[0] == "--bin":
            binary = argv[1]
        else:
            plant = ["--plant", argv[1]]
        argv = argv[2:]
    with tempfile.TemporaryDirectory() as d:
        sched = os.path.join(d, "grasp.toml")
        with open(sched, "w") as f:
            f.write(schedule())
        for cfg in argv or ["none"]:
            rec = os.path.join(d, "run.csv")
            extra = [] if cfg == "none" else ["--controller-config", cfg]
            run = subprocess.run([binary, "run", "--lockstep", "--schedule", sched, "--record",
                                  rec, *plant, *extra], capture_output=True, text=True)
            if run.returncode != 0:
                sys.exit(f"{cfg}: smagrip run failed:\n{run.stderr}")
            steps = per_step(rec)
            if not steps:
                sys.exit(f"{cfg}: the run ended before the 1 °C steps (a fault?)")
            times = [t for t, _ in steps if t is not None]
            spread = f"{min(times):.1f}-{max(times):.1f} s" if times else "none"
            median = statistics.median([60.0 if t is None else t for t, _ in steps])
            print(f"{cfg}: settled {len(times)}/{len(steps)} steps, {spread} "
                  f"(median {median:.1f} s); worst overshoot {max(o for _, o in steps):.2f} °C")


if __name__ == "__main__":
    main(sys.argv[1:])
