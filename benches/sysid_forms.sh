#!/usr/bin/env bash
# Form or search (docs/sysid.md): all eight effects with one of the generator's laws drawn in the
# form sysid fits (`synth --candidate-forms`), or all seven that have one, then `smagrip sysid`;
# one tab-separated line each:
#   forms, seed, held-out RMSE improved, × noise, fit RMSE, named
#
#   SEEDS="1 2" bash benches/sysid_forms.sh [SMAGRIP_BINARY] [WORK_DIR] > forms.tsv
#   EFFECTS=<list>    hide these instead of all eight
#   FORMS="a b,c"     the form lists to run instead of each one and all seven
#   WITHOUT_WANDER=1  leave out the electronics' slow wander (synth --without-wander)
# Recordings are kept in WORK_DIR, named by the hidden effects, the forms and the wander.
#
# About 10 s per line on 2 cores (release build).
set -euo pipefail
BIN=${1:-target/release/smagrip}
WORK=${2:-target/sysid-forms}
mkdir -p "$WORK"
ALL=${EFFECTS:-sensor_lag,actuation_delay,latent_heat,enclosure_heating,fan_dynamics,ambient_drift,radiation,power_dependence}
NO_WANDER=$([ "${WITHOUT_WANDER:-0}" = 1 ] && echo 1 || true)
SEVEN=sensor_lag,actuation_delay,enclosure_heating,fan_dynamics,ambient_drift,radiation,power_dependence
for forms in ${FORMS:-none sensor_lag actuation_delay enclosure_heating fan_dynamics ambient_drift radiation \
  power_dependence $SEVEN}; do
  for s in ${SEEDS:-1 2}; do
    f="$WORK/$(echo "$ALL" | tr , +)@$(echo "$forms" | tr , +)${NO_WANDER:+@nowander}-$s.csv"
    [ -f "$f" ] || "$BIN" synth --effects "$ALL" --seed "$s" --minutes 40 \
      $([ "$forms" = none ] || echo --candidate-forms "$forms") ${NO_WANDER:+--without-wander} \
      --out "$f" >/dev/null
    "$BIN" sysid --recording "$f" --json 2>/dev/null | python3 -c '
import json, sys
forms, s = sys.argv[1], sys.argv[2]
j = json.load(sys.stdin)
i = j["improved"]
label = "all seven" if forms.count(",") == 6 else forms
print("\t".join([label, s, "%.3f" % i["holdout_rmse_c"], "%.1f" % (i["holdout_rmse_c"] / j["noise_c"]),
                 "%.3f" % i["rmse_c"], "%d: %s" % (len(i["effects"]), ",".join(i["effects"]))]))
' "$forms" "$s"
  done
done
