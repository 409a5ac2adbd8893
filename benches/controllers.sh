#!/usr/bin/env bash
# The controller table of docs/results.md: every controller on the nominal plant, the eight
# robustness corners and the concealed-effect (synth) plants, one Markdown row each.
#
#   bash benches/controllers.sh [SMAGRIP_BINARY] > rows.md
#
# Every figure is `smagrip eval … --json` (docs/eval.md); the command of each row is printed
# beside it. Runs in ≈ 2 minutes on 2 cores (release build).
set -euo pipefail
BIN=${1:-target/release/smagrip}
ALL=sensor_lag,actuation_delay,latent_heat,enclosure_heating,fan_dynamics,ambient_drift,radiation,power_dependence

row() { # label, plant label, eval args…
  local label=$1 plant=$2; shift 2
  "$BIN" eval "$@" --json 2>/dev/null | python3 -c '
import json, sys
label, plant, cmd = sys.argv[1], sys.argv[2], sys.argv[3]
r = json.load(sys.stdin)
if "rows" in r:  # robustness: means over the corners, worst overshoot
    cells = ["{:.3f}".format(r["mean_sse_below_50_c"]), "{:.3f}".format(r["mean_sse_50_to_70_c"]),
             "{:.2f}".format(r["worst_overshoot_c"]), "—", "{:.2f}".format(r["mean_tracking_mae_c"]), "—"]
else:
    s, t = r["summary"], r["tracking"]
    cells = ["{:.3f}".format(s["sse_below_50_c"]), "{:.3f}".format(s["sse_50_to_70_c"]),
             "{:.2f}".format(s["max_overshoot_c"]), "{}/{}".format(t["steps_settled"], t["steps"]),
             "{:.2f}".format(t["mae_c"]), "{:.0f}".format(s["mean_switches_per_min"])]
print("| " + " | ".join([label, plant] + cells + ["`smagrip " + cmd + "`"]) + " |")
' "$label" "$plant" "eval $*"
}

echo "| controller | plant | SSE < 50 °C | SSE 50–70 °C | max overshoot | tracking settled | tracking MAE | switches/min (steady) | command |"
echo "|---|---|---|---|---|---|---|---|---|"
controllers=(
  "paper DQN (models/dqn-paper.onnx), network alone|--controller dqn --model models/dqn-paper.onnx --controller-config models/dqn-network-only.toml"
  "DQN, history (models/dqn.onnx), network alone|--controller dqn --controller-config models/dqn-network-only.toml"
  "DQN, history + integral trim, aiming at the setpoint|--controller dqn --controller-config models/dqn-no-reference.toml"
  "DQN, history + reference path + integral trim (default)|--controller dqn"
  "MPC (nominal plant file)|--controller mpc"
  "PID|--controller pid"
  "bang-bang|--controller bangbang"
)
for c in "${controllers[@]}"; do
  label=${c%%|*}; args=${c#*|}
  # shellcheck disable=SC2086
  row "$label" "nominal" $args
  # shellcheck disable=SC2086
  row "$label" "robustness corners (mean)" $args --robustness
  for s in 1 2 3; do
    # shellcheck disable=SC2086
    row "$label" "synth, all eight effects, seed $s" $args --synth-effects $ALL --synth-seed $s
  done
  for s in 1 2; do
    # shellcheck disable=SC2086
    row "$label" "synth, sensor_lag + actuation_delay, seed $s" $args --synth-effects sensor_lag,actuation_delay --synth-seed $s
  done
done
