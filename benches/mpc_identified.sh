#!/usr/bin/env bash
# The MPC on the plant file `sysid` identified, evaluated on the synth plant the recording came
# from (docs/controllers.md): for each seed, a 40-minute `smagrip synth` recording with all eight
# effects, `smagrip sysid --out` on it, then `smagrip eval --controller mpc --plant
# DIR/improved-plant.toml --synth-effects <all eight> --synth-seed N`. One line per seed:
#   seed, SSE < 50 °C, SSE 50–70 °C, max overshoot, tracking settled, steady switches/min
#
#   SEEDS="7 8 9" bash benches/mpc_identified.sh [CONTROLLER_CONFIG] [SMAGRIP_BINARY] [WORK_DIR]
#
# Seeds 7–9 are the tuning seeds of the MPC experiments; 4–6 are issue #11's acceptance seeds
# (what `smagrip adapt` sees). Recordings and sysid outputs are kept in WORK_DIR for re-runs.
set -euo pipefail
CFG=${1:-}
BIN=${2:-target/release/smagrip}
WORK=${3:-target/mpc-identified}
ALL=sensor_lag,actuation_delay,latent_heat,enclosure_heating,fan_dynamics,ambient_drift,radiation,power_dependence
mkdir -p "$WORK"
for s in ${SEEDS:-7 8 9}; do
  f="$WORK/all8-$s.csv"
  [ -f "$f" ] || "$BIN" synth --effects "$ALL" --seed "$s" --minutes 40 --out "$f" >/dev/null 2>&1
  [ -f "$WORK/sysid-$s/improved-plant.toml" ] ||
    "$BIN" sysid --recording "$f" --out "$WORK/sysid-$s" >/dev/null 2>&1
  "$BIN" eval --controller mpc ${CFG:+--controller-config "$CFG"} --plant "$WORK/sysid-$s/improved-plant.toml" \
    --synth-effects "$ALL" --synth-seed "$s" --json 2>/dev/null | python3 -c '
import json, sys
r = json.load(sys.stdin); s = r["summary"]; t = r["tracking"]
print("%s\t%.3f\t%.3f\t%.2f\t%d/%d\t%.0f" % (sys.argv[1], s["sse_below_50_c"], s["sse_50_to_70_c"],
      s["max_overshoot_c"], t["steps_settled"], t["steps"], s["mean_switches_per_min"]))
' "$s"
done
