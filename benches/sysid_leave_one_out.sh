#!/usr/bin/env bash
# Which of the generator's laws keeps sysid's held-out RMSE above the noise? For each seed, the
# all-eight plant is drawn again with one hidden effect left out (a seed draws every effect's
# parameters whatever is asked, so the other seven are the same plant's), recorded for 40 minutes,
# and analysed; one tab-separated line each:
#   seed, effect left out, named, fit RMSE, held-out RMSE, held-out / noise, seconds, names
#
#   SEEDS="1 2" bash benches/sysid_leave_one_out.sh [SMAGRIP_BINARY] [WORK_DIR] > loo.tsv
#
# docs/sysid.md ("Which of the generator's laws keeps seeds 1 and 2 above 2× the noise") has the
# table. About 1.5 minutes for two seeds on 2 cores (release build).
set -euo pipefail
BIN=${1:-target/release/smagrip}
WORK=${2:-target/sysid-leave-one-out}
mkdir -p "$WORK"
ALL="sensor_lag actuation_delay latent_heat enclosure_heating fan_dynamics ambient_drift radiation power_dependence"
for s in ${SEEDS:-1 2}; do
  for drop in $ALL; do
    effects=$(for e in $ALL; do [ "$e" != "$drop" ] && printf '%s,' "$e"; done | sed 's/,$//')
    f="$WORK/s$s-without-$drop.csv"
    [ -f "$f" ] || "$BIN" synth --effects "$effects" --seed "$s" --minutes 40 --out "$f" >/dev/null 2>&1
    "$BIN" sysid --recording "$f" --json 2>/dev/null | python3 -c '
import json, sys
j = json.load(sys.stdin)
held_out, noise = j["improved"]["holdout_rmse_c"], j["noise_c"]
named = sorted(f["effect"] for f in j["findings"])
print("\t".join([sys.argv[1], sys.argv[2], str(len(named)), "%.3f" % j["improved"]["rmse_c"],
                 "%.3f" % held_out, "%.1f" % (held_out / noise), "%.1f" % j["elapsed_s"],
                 ",".join(named) or "-"]))
' "$s" "$drop"
  done
done
