#!/usr/bin/env python3
"""When does a steady-state test's overshoot peak: on the approach, or in the limit cycle after it?

The tests of benches/dqn_overshoot.py (nominal, synth all eight effects at seeds 1-9, synth lag +
delay at seeds 1-8: 144 tests), recorded (`smagrip eval --record-dir`); for every test whose
overshoot is above 0.5 °C, the time from the reading's first crossing of the setpoint to its peak.
A peak within 15 s of the crossing is the approach's (the spring already hotter than the lagging
reading when the controller stops heating); a later one is the ripple of the limit cycle.

    python3 benches/dqn_overshoot_timing.py [--bin target/release/smagrip] [EVAL ARGS...]
"""
import csv
import glob
import os
import subprocess
import sys
import tempfile

sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))
from dqn_overshoot import binary_and_args, pooled_plants  # noqa: E402  (the same 144 tests)


def main(argv):
    binary, args = binary_and_args(argv)
    plants = pooled_plants()
    tests = []
    for name, plant in plants:
        with tempfile.TemporaryDirectory() as d:
            subprocess.run([binary, "eval", *args, *plant, "--record-dir", d],
                           capture_output=True, check=True)
            for path in sorted(glob.glob(f"{d}/sp*.csv")):
                setpoint_c = float(path.rsplit("sp", 1)[1][:-4])
                rows = list(csv.DictReader(open(path)))
                temp = [float(r["temp_c"]) for r in rows]
                t = [float(r["t_s"]) for r in rows]
                cross = next((i for i, x in enumerate(temp) if x >= setpoint_c), None)
                if cross is None:
                    continue
                peak = max(range(cross, len(temp)), key=lambda i: temp[i])
                tests.append((name, setpoint_c, temp[peak] - setpoint_c, t[peak] - t[cross]))
    big = [x for x in tests if x[2] > 0.5]
    approach = [x for x in big if x[3] < 15.0]
    print(f"{' '.join(args)}: {len(tests)} tests, {len(big)} above 0.5 °C, "
          f"{len(approach)} of them peaking within 15 s of the first crossing (the approach)")
    for name, sp, over, dt in sorted(big, key=lambda x: -x[2])[:10]:
        print(f"  {name:14s} {sp:4.0f} °C: {over:.2f} °C, {dt:5.1f} s after the crossing")


if __name__ == "__main__":
    main(sys.argv[1:])
