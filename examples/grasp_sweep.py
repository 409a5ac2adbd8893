#!/usr/bin/env python3
"""Run the paper's grasp procedure on every object of the daemon's catalog, one job after
the other, and save each job's own recording next to a summary.

    python3 examples/grasp_sweep.py --out sweep/ [--hold-s 60] [--objects grape,plug_socket]

Writes sweep/summary.csv (object, state, grasp temperature, attempts, job id, run id) and
sweep/job-<id>-<object>.csv (exactly that job's rows, proto/recording.md) — with several
springs one per spring, job-<id>-<object>-<spring>.csv, each spring's rows of its own run. The
gripper returns to idle after each job unless the daemon or --after-job says hold.
"""

import argparse
import csv
import sys
from pathlib import Path

from smagrip_client import Client


def main() -> int:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--url", help="daemon (default $SMAGRIP_URL or http://127.0.0.1:8080)")
    p.add_argument("--out", type=Path, required=True, help="directory for the CSVs")
    p.add_argument("--objects", help="comma-separated catalog names (default: the whole catalog)")
    p.add_argument("--start-c", type=float, default=35.0)
    p.add_argument("--hold-s", type=float, default=60.0, help="hold per attempt, engine seconds")
    p.add_argument("--max-c", type=float, default=75.0)
    p.add_argument("--after-job", choices=["idle", "hold"], default="idle")
    a = p.parse_args()
    a.out.mkdir(parents=True, exist_ok=True)
    with Client(a.url) as c:
        springs = [s.name for s in c.springs()]
        names = a.objects.split(",") if a.objects else [o["name"] for o in c.grasp_objects()]
        rows = []
        for name in names:
            job = c.submit_grasp_job(name, start_c=a.start_c, hold_s=a.hold_s, max_c=a.max_c, after_job=a.after_job)
            job = c.wait_grasp_job(job.id)
            saved = []
            if job.run_id is not None and job.started_t_s is not None:
                if len(springs) == 1:
                    saved.append(c.save_grasp_job_recording(job.id, a.out / f"job-{job.id}-{name}.csv"))
                else:
                    for s in springs:
                        path = a.out / f"job-{job.id}-{name}-{s}.csv"
                        saved.append(c.save_grasp_job_recording(job.id, path, spring=s))
            verdicts = " ".join(f"{x.temp_c:g}:{x.verdict}" for x in job.attempts)
            print(f"{name:24} {job.state:10} {job.final_temp_c or '':>6} °C  {verdicts}  {job.error or ''}")
            rows.append([name, job.state, job.final_temp_c, len(job.attempts), job.id, job.run_id, ";".join(p.name for p in saved)])
        with open(a.out / "summary.csv", "w", newline="") as f:
            w = csv.writer(f)
            w.writerow(["object", "state", "grasp_temp_c", "attempts", "job_id", "run_id", "recording"])
            w.writerows(rows)
    return 0


if __name__ == "__main__":
    sys.exit(main())
