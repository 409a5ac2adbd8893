#!/usr/bin/env bash
# The sysid matrix of docs/sysid.md: for every hidden-effect case (none, each single effect, the
# three combinations, all eight; room_cycle, the ninth, is not part of "all eight") and seed, a 40-minute `smagrip synth` recording and
# `smagrip sysid --json` on it; one tab-separated line each:
#   hidden, seed, held-out RMSE nominal, improved, noise, EXACT|miss, hits/truth, named, seconds
#
#   SEEDS="1 2 3" bash benches/sysid_matrix.sh [SMAGRIP_BINARY] [WORK_DIR] > matrix.tsv
#   VENTILATED=1 …   the hidden chamber is ventilated by the fan (synth --ventilated-chamber);
#                    use another WORK_DIR, the recordings differ
#
# Seeds 1–3 are the ones the gates were chosen on; 4 and 5 are the validation seeds. About
# 3 minutes per seed on 2 cores (release build); recordings are kept in WORK_DIR for re-runs.
set -euo pipefail
BIN=${1:-target/release/smagrip}
WORK=${2:-target/sysid-matrix}
mkdir -p "$WORK"
ALL=sensor_lag,actuation_delay,latent_heat,enclosure_heating,fan_dynamics,ambient_drift,radiation,power_dependence
for e in none sensor_lag actuation_delay latent_heat enclosure_heating fan_dynamics ambient_drift radiation \
  power_dependence room_cycle sensor_lag,latent_heat enclosure_heating,fan_dynamics \
  actuation_delay,ambient_drift,power_dependence "$ALL"; do
  for s in ${SEEDS:-1 2 3}; do
    f="$WORK/$(echo "$e" | tr , +)-$s.csv"
    [ -f "$f" ] || "$BIN" synth --effects "$e" --seed "$s" --minutes 40 ${VENTILATED:+--ventilated-chamber} \
      --out "$f" >/dev/null 2>&1
    "$BIN" sysid --recording "$f" --json 2>/dev/null | python3 -c '
import json, sys
e, s = sys.argv[1], sys.argv[2]
j = json.load(sys.stdin)
named = sorted(f["effect"] for f in j["findings"])
truth = [] if e == "none" else sorted(e.split(","))
hits = len(set(named) & set(truth))
nominal, improved = j["nominal"]["holdout_rmse_c"], j["improved"]["holdout_rmse_c"]
cells = [e, s, "%.3f" % nominal, "%.3f" % improved, "%.3f" % j["noise_c"],
         "EXACT" if named == truth else "miss", "%d/%d" % (hits, len(truth)),
         ",".join(named) or "-", "%.1f" % j["elapsed_s"]]
print("\t".join(cells))
' "$e" "$s"
  done
done
