#!/usr/bin/env python3
"""Write a scene and a batch of random Panda plans for timing `rail verify` whole-process.

Scene: 10 boxes (half extents 0.05-0.15 m, random yaw) centred 0.75-1.0 m from the base at
heights 0.1-0.9 m. Plans: 16 steps at dt = 0.05 s, each joint with a random start inside
its limits, start speed in [-0.5, 0.5] rad/s and one constant acceleration in [-2, 2] rad/s^2
(knots exact, so the tracking assumption holds). Some plans conflict, some leave the limits:
"any mix", as issue 10 asks. Deterministic for --seed.

    scripts/bench-batch.py --plans 1000 --seed 1 --out /tmp/batch
    time RAYON_NUM_THREADS=1 rail verify --scene /tmp/batch/scene.json --plan /tmp/batch/plans.json > /dev/null
"""
import argparse, json, math, os, random

Q_MIN = [-2.8973, -1.7628, -2.8973, -3.0718, -2.8973, -0.0175, -2.8973]
Q_MAX = [2.8973, 1.7628, 2.8973, -0.0698, 2.8973, 3.7525, 2.8973]

def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--plans", type=int, default=1000)
    ap.add_argument("--seed", type=int, default=1)
    ap.add_argument("--out", required=True)
    a = ap.parse_args()
    rng = random.Random(a.seed)
    obstacles = []
    for _ in range(10):
        r, th, z = rng.uniform(0.75, 1.0), rng.uniform(-math.pi, math.pi), rng.uniform(0.1, 0.9)
        yaw = rng.uniform(-math.pi, math.pi)
        obstacles.append({"center": [r * math.cos(th), r * math.sin(th), z],
                          "half_extents": [rng.uniform(0.05, 0.15) for _ in range(3)],
                          "rotation": [math.cos(yaw / 2), 0.0, 0.0, math.sin(yaw / 2)]})
    plans = []
    dt, steps = 0.05, 16
    for _ in range(a.plans):
        q0 = [rng.uniform(lo + 0.1, hi - 0.1) for lo, hi in zip(Q_MIN, Q_MAX)]
        v0 = [rng.uniform(-0.5, 0.5) for _ in range(7)]
        acc = [rng.uniform(-2.0, 2.0) for _ in range(7)]
        q = [[q0[j] + v0[j] * i * dt + 0.5 * acc[j] * (i * dt) ** 2 for j in range(7)] for i in range(steps + 1)]
        qd = [[v0[j] + acc[j] * i * dt for j in range(7)] for i in range(steps + 1)]
        plans.append({"dt": dt, "q": q, "qd": qd})
    os.makedirs(a.out, exist_ok=True)
    with open(os.path.join(a.out, "scene.json"), "w") as f:
        json.dump({"robot": "panda", "obstacles": obstacles}, f)
    with open(os.path.join(a.out, "plans.json"), "w") as f:
        json.dump(plans, f)

if __name__ == "__main__":
    main()
