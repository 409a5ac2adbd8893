#!/usr/bin/env python3
"""Spread of the steady-state tests' overshoot and error over many plants, for one controller.

A single plant's "max overshoot" is the worst of eight tests, and for the DQN it is the first
minute's ripple of a limit cycle that is chaotic in the network's inputs; this pools every test of
the nominal plant, synth all eight effects at seeds 1-9 and synth lag + delay at seeds 1-8
(144 tests) so that two configurations can be compared on more than eight draws.

    python3 benches/dqn_overshoot.py [--bin target/release/smagrip] [EVAL ARGS...]
    python3 benches/dqn_overshoot.py --controller dqn
    python3 benches/dqn_overshoot.py --controller dqn --controller-config models/dqn-network-only.toml
    python3 benches/dqn_overshoot.py --tuning --controller dqn --model D/dqn.onnx

`--tuning` pools the 96 tests that DQN-side changes are tuned on instead (synth all eight effects
at seeds 4-9, lag + delay at seeds 3-8: none of issue #11's acceptance plants).

Every figure is `smagrip eval ... --json` (docs/eval.md).
"""
import json
import subprocess
import sys

ALL = ("sensor_lag,actuation_delay,latent_heat,enclosure_heating,fan_dynamics,"
       "ambient_drift,radiation,power_dependence")


def tuning_plants():
    """The 12 tuning plants, as (name, `smagrip eval` arguments)."""
    plants = [(f"all eight s{s}", ["--synth-effects", ALL, "--synth-seed", str(s)])
              for s in range(4, 10)]
    plants += [(f"lag+delay s{s}", ["--synth-effects", "sensor_lag,actuation_delay",
                                    "--synth-seed", str(s)]) for s in range(3, 9)]
    return plants


def pooled_plants():
    """The 18 plants of the pool, as (name, `smagrip eval` arguments)."""
    plants = [("nominal", [])]
    plants += [(f"all eight s{s}", ["--synth-effects", ALL, "--synth-seed", str(s)])
               for s in range(1, 10)]
    plants += [(f"lag+delay s{s}", ["--synth-effects", "sensor_lag,actuation_delay",
                                    "--synth-seed", str(s)]) for s in range(1, 9)]
    return plants


def binary_and_args(argv):
    """`[--bin PATH] [EVAL ARGS...]` → the binary and the eval arguments (default: the DQN)."""
    binary = "target/release/smagrip"
    if argv[:1] == ["--bin"]:
        binary, argv = argv[1], argv[2:]
    return binary, argv or ["--controller", "dqn"]


def main(argv):
    tuning = argv[:1] == ["--tuning"]
    binary, args = binary_and_args(argv[1:] if tuning else argv)
    overshoot, error = [], []
    for _, plant in (tuning_plants() if tuning else pooled_plants()):
        out = subprocess.run([binary, "eval", "--json", *args, *plant],
                             capture_output=True, text=True, check=True).stdout
        for test in json.loads(out)["setpoints"]:
            overshoot.append(test["overshoot_c"])
            error.append(test["steady_state_error_c"])
    overshoot.sort()
    n = len(overshoot)
    print(f"{' '.join(args)}: {n} tests; overshoot mean {sum(overshoot) / n:.3f} °C, "
          f"median {overshoot[n // 2]:.3f}, p90 {overshoot[int(0.9 * n)]:.3f}, "
          f"max {overshoot[-1]:.3f}, above 0.5 °C {sum(o > 0.5 for o in overshoot) / n:.0%}; "
          f"steady-state error mean {sum(error) / n:.4f} °C")


if __name__ == "__main__":
    main(sys.argv[1:])
