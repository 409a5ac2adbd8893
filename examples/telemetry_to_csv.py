#!/usr/bin/env python3
"""Log the live telemetry stream to a CSV file, one row per control tick.

    python3 examples/telemetry_to_csv.py --out telemetry.csv [--seconds 60]

Columns: wall-clock time, engine t_s, setpoint, measured temperature, duty, fan, action,
controller, state. Samples a slow reader missed are counted (the daemon never waits for it).
"""

import argparse
import csv
import sys
import time
from datetime import datetime, timezone
from pathlib import Path

from smagrip_client import Client


def main() -> int:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--url", help="daemon (default $SMAGRIP_URL or http://127.0.0.1:8080)")
    p.add_argument("--out", type=Path, required=True)
    p.add_argument("--seconds", type=float, default=60.0, help="wall seconds to log")
    a = p.parse_args()
    rows = skipped = 0
    with Client(a.url) as c, c.stream() as stream, open(a.out, "w", newline="") as f:
        w = csv.writer(f)
        w.writerow(["wall_time", "t_s", "setpoint_c", "temp_c", "duty_pct", "fan", "action", "controller", "state"])
        for m in stream.iter(deadline=time.monotonic() + a.seconds):
            if m["type"] == "lagged":
                skipped += m["skipped"]
            elif m["type"] == "sample":
                now = datetime.now(timezone.utc).isoformat(timespec="milliseconds")
                w.writerow([now, m["t_s"], m["setpoint_c"] if m["setpoint_c"] is not None else "", m["temp_c"] if m["temp_c"] is not None else "", m["duty_pct"], int(m["fan"]), m["action"], m["controller"], m["state"]])
                rows += 1
    print(f"{rows} samples to {a.out}" + (f", {skipped} skipped by the daemon (slow reader)" if skipped else ""))
    return 0


if __name__ == "__main__":
    sys.exit(main())
