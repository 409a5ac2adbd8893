#!/usr/bin/env python3
"""Set a temperature, wait until the spring has settled there, print how long it took.

    python3 examples/setpoint_and_wait.py 45 [--url http://127.0.0.1:8080] [--idle-after]

Token (if the daemon has one): $SMAGRIP_TOKEN.
"""

import argparse
import sys
import time

from smagrip_client import Client, SmagripError


def main() -> int:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("temp_c", type=float, help="setpoint, °C")
    p.add_argument("--url", help="daemon (default $SMAGRIP_URL or http://127.0.0.1:8080)")
    p.add_argument("--timeout-s", type=float, default=600, help="give up after this many wall seconds")
    p.add_argument("--idle-after", action="store_true", help="return to idle once settled")
    a = p.parse_args()
    with Client(a.url) as c:
        try:
            c.set_setpoint(a.temp_c)
        except SmagripError as e:
            print(f"setpoint refused: {e}", file=sys.stderr)
            return 2
        t0_wall, t0_engine = time.monotonic(), c.status().engine_time_s or 0.0
        s = c.wait_settled(a.temp_c, timeout_s=a.timeout_s)
        print(
            f"settled at {s.temp_c:.2f} °C (setpoint {a.temp_c} °C) after {s.t_s - t0_engine:.1f} engine s "
            f"({time.monotonic() - t0_wall:.1f} wall s), controller {s.controller}, duty {s.duty_pct:.0f} %"
        )
        if a.idle_after:
            c.idle()
    return 0


if __name__ == "__main__":
    sys.exit(main())
