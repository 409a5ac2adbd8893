#!/usr/bin/env python3
"""Play an identification experiment on the gripper and save its recording for `smagrip sysid`.

    smagrip excite --report report/report.json --out experiment.toml
    python3 examples/run_experiment.py experiment.toml --out experiment.csv [--spring default] [--url URL]
    smagrip sysid --recording experiment.csv

The daemon plays the file on the spring tick by tick (setpoints under the spring's controller,
open-loop duty and fan holds under the supervisor's limits) and records it as one run; this
script waits for the end and writes that run's canonical CSV. Token (if the daemon has one):
$SMAGRIP_TOKEN.
"""

import argparse
import sys
import time
from pathlib import Path

from smagrip_client import Client, SmagripError


def main() -> int:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("experiment", type=Path, help="the experiment file (smagrip excite --out)")
    p.add_argument("--out", type=Path, required=True, help="where to write the run's recording (CSV)")
    p.add_argument("--spring", default="default", help="which spring plays it (GET /api/v1/springs)")
    p.add_argument("--url", help="daemon (default $SMAGRIP_URL or http://127.0.0.1:8080)")
    a = p.parse_args()
    with Client(a.url) as c:
        t0 = time.monotonic()
        try:
            run = c.run_experiment(a.experiment, spring=a.spring)
        except SmagripError as e:
            where = f" ({e.field})" if e.field else ""
            print(f"experiment refused or stopped{where}: {e}", file=sys.stderr)
            return 2
        a.out.write_text(c.run_recording(run.id), encoding="utf-8")
        print(
            f"run {run.id} on spring {run.spring}: {run.samples} samples in {time.monotonic() - t0:.1f} wall s "
            f"-> {a.out}\nnext: smagrip sysid --recording {a.out}"
        )
    return 0


if __name__ == "__main__":
    sys.exit(main())
