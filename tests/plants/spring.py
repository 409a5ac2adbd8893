#!/usr/bin/env python3
"""A lab's own spring model, in another process: the plant `smagrip eval --external-plant` drives.

Protocol (docs/eval.md): print the first temperature; then for every action index 0-11 read on
stdin, advance one control period under it and print the next temperature. SMAGRIP_PERIOD_S and
SMAGRIP_SEED come from the environment.

Its physics is deliberately not smagrip's: explicit Euler at 10 ms, a thermistor with a 1.5 s lag,
a heater whose power falls 0.2 %/K, and Gaussian noise rounded to 0.01 °C.
"""
import os
import random
import sys

period_s = float(os.environ["SMAGRIP_PERIOD_S"])
rng = random.Random(int(os.environ["SMAGRIP_SEED"]))
heat_capacity = 0.9        # J/K
power_w = 2.0
h_a_still = 0.018          # W/K
h_a_fan = 0.11
ambient_c = 24.0
lag_s = 1.5
mode = os.environ.get("SPRING_MODE", "")

spring_c = ambient_c
sensor_c = ambient_c


def reading():
    return round(sensor_c + rng.gauss(0.0, 0.04), 2)


print(f"{reading():.4f}", flush=True)
sys.stderr.write(f"spring.py: period {period_s} s, seed {os.environ['SMAGRIP_SEED']}\n")
lines = 0
for line in sys.stdin:
    lines += 1
    action = int(line)
    duty = 0.0 if action == 11 else action / 10.0
    fan = action == 11
    steps = round(period_s / 0.01)
    for _ in range(steps):
        p = duty * power_w / (1.0 + 0.002 * (spring_c - 25.0))
        loss = (h_a_fan if fan else h_a_still) * (spring_c - ambient_c)
        spring_c += 0.01 * (p - loss) / heat_capacity
        sensor_c += 0.01 * (spring_c - sensor_c) / lag_s
    if mode == "garbage" and lines == 5:
        print("overheated!", flush=True)
        continue
    if mode == "exit" and lines == 5:
        sys.exit(3)
    print(f"{reading():.4f}", flush=True)
