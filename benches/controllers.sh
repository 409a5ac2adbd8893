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
MODELS=${MODELS:-"dqn-paper:--model models/dqn-paper.onnx dqn:--model models/dqn.onnx"}

row() { # label, plant label, eval args…
  local label=$1 plant=$2; shift 2
  "$BIN" eval "$@" --json 2>/dev/null | python3 -c '
import json, sys
label, plant, cmd = sys.argv[1], sys.argv[2], sys.argv[3]
r = json.load(sys.stdin)
if "rows" in r:  # robustness: means over the corners, worst overshoot
    print(f"| {label} | {plant} | {r[\"mean_sse_below_50_c\"]:.3f} | {r[\"mean_sse_50_to_70_c\"]:.3f} | {r[\"worst_overshoot_c\"]:.2f} | — | {r[\"mean_tracking_mae_c\"]:.2f} | — | `{cmd}` |")
else:
    s, t = r["summary"], r["tracking"]
    print(f"| {label} | {plant} | {s[\"sse_below_50_c\"]:.3f} | {s[\"sse_50_to_70_c\"]:.3f} | {s[\"max_overshoot_c\"]:.2f} | {t[\"steps_settled\"]}/{t[\"steps\"]} | {t[\"mae_c\"]:.2f} | {s[\"mean_switches_per_min\"]:.0f} | `{cmd}` |")
' "$label" "$plant" "eval $*"
}

echo "| controller | plant | SSE < 50 °C | SSE 50–70 °C | max overshoot | tracking settled | tracking MAE | switches/min (steady) | command |"
echo "|---|---|---|---|---|---|---|---|---|"
controllers=()
for m in $MODELS; do controllers+=("${m%%:*}|--controller dqn ${m#*:}"); done
controllers+=("MPC|--controller mpc" "PID|--controller pid" "bang-bang|--controller bangbang")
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
