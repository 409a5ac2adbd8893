#!/usr/bin/env bash
# docs/sysid.md, "The session and the experiment fitted together": for each case, a 40-minute
# `smagrip synth` session, `sysid` on it, the experiment `excite` proposes from that report, the
# experiment played on the same concealed plant (`synth --session 1 --schedule`), and `sysid` on the
# session with `--experiment`. One tab-separated line per case:
#   hidden, seed, session alone: held-out RMSE nominal → improved, named;
#   proposed experiment (or -); together: held-out RMSE, named, per-recording held-out RMSE, seconds
#
#   bash benches/sysid_experiment.sh [SMAGRIP_BINARY] [WORK_DIR] > experiment.tsv
#   CASES="radiation:3 all:6" bash benches/sysid_experiment.sh    # a subset
#   ROOM_OFFSET_C=3 ROOM_PER_EXPERIMENT=1 CASES="radiation:3 all:4 all:6" bash benches/sysid_experiment.sh
#     the experiment played in a room 3 °C warmer (`synth --room-offset-c`), and fitted with a
#     room of its own (`sysid --room-per-experiment`; without ROOM_PER_EXPERIMENT: one room)
#
# A case is HIDDEN:SEED[:MINUTES[:EXCITE]]: the session lasts MINUTES (40), and with EXCITE the
# experiment is `excite --effects EXCITE` instead of what the session's report proposes. Default
# cases: radiation at seed 2 in a 30-minute session with the radiation experiment (docs/sysid.md's
# radiation case: that session names the power dependence), radiation at seed 3 (40 minutes: the
# session names radiation itself, and excite proposes the power dependence and the room cycle), and
# all eight effects at seeds 1–6. About 3 minutes on 2 cores (release build); recordings are kept
# in WORK_DIR.
set -euo pipefail
BIN=${1:-target/release/smagrip}
WORK=${2:-target/sysid-experiment}
mkdir -p "$WORK"
ALL=sensor_lag,actuation_delay,latent_heat,enclosure_heating,fan_dynamics,ambient_drift,radiation,power_dependence
summary='
import json, sys
j = json.load(open(sys.argv[1]))
named = ",".join(sorted(f["effect"] for f in j["findings"])) or "-"
per = " ".join("%s=%.3f%s" % (f["recording"].replace(" ", ""), f["improved_holdout_rmse_c"],
               " room%+.2f" % f["room_offset_c"] if "room_offset_c" in f else "") for f in j["fitted"])
print("%.3f→%.3f\t%s\t%s\t%.1f" % (j["nominal"]["holdout_rmse_c"], j["improved"]["holdout_rmse_c"], named, per, j["elapsed_s"]))
'
for case in ${CASES:-radiation:2:30:radiation radiation:3 all:1 all:2 all:3 all:4 all:5 all:6}; do
  IFS=: read -r hidden seed minutes excite_effects <<<"$case"
  minutes=${minutes:-40}
  effects=$hidden
  [ "$hidden" = all ] && effects=$ALL
  base="$WORK/$hidden-$seed${excite_effects:+-$minutes-$excite_effects}"
  [ -f "$base.csv" ] || "$BIN" synth --effects "$effects" --seed "$seed" --minutes "$minutes" --out "$base.csv" >/dev/null 2>&1
  "$BIN" sysid --recording "$base.csv" --out "$base.report" --json >"$base.json" 2>/dev/null
  alone=$(python3 -c "$summary" "$base.json" | cut -f1,2)
  if [ -n "$excite_effects" ]; then
    excite=(--effects "$excite_effects")     # the named experiment, not the report's
  else
    excite=(--report "$base.report/report.json")
  fi
  if "$BIN" excite "${excite[@]}" --out "$base.experiment.toml" >"$base.excite.txt" 2>&1; then
    proposed=$(sed -e 's/^[^:]*: //' "$base.excite.txt" | tail -1)
    x="$base.experiment${ROOM_OFFSET_C:+.room$ROOM_OFFSET_C}"
    "$BIN" synth --effects "$effects" --seed "$seed" --session 1 --schedule "$base.experiment.toml" \
      --room-offset-c "${ROOM_OFFSET_C:-0}" --out "$x.csv" >/dev/null 2>&1
    "$BIN" sysid --recording "$base.csv" --experiment "$x.csv" \
      ${ROOM_PER_EXPERIMENT:+--room-per-experiment} --json >"$base.both.json" 2>/dev/null
    together=$(python3 -c "$summary" "$base.both.json")
  else
    proposed=-
    together=-
  fi
  printf '%s\t%s\t%s\t%s\t%s\n' "$hidden" "$seed" "$alone" "$proposed" "$together"
done
