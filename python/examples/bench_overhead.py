#!/usr/bin/env python3
"""Overhead of a Python call over the Rust call: median microseconds per verification of
the same plan (the README's two Panda plans), through `scene.verify` (NumPy arrays in,
Verdict out, GIL released and re-taken) and timed inside Rust (`Scene._bench_verify`: the
same verifier construction and verification, no Python in between). One thread.

    python python/examples/bench_overhead.py [--iters 2000]
"""

import argparse
import json
import statistics
import time
from pathlib import Path

import numpy as np

import rail

EXAMPLES = Path(__file__).resolve().parents[2] / "examples"


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--iters", type=int, default=2000)
    a = ap.parse_args()
    scene = rail.Scene.from_json(EXAMPLES / "panda_scene.json")
    plans = json.loads((EXAMPLES / "panda_plans_batch.json").read_text())
    print(f"{'plan':<28} {'python us':>10} {'rust us':>10} {'overhead us':>12}")
    for i, p in enumerate(plans):
        q, qd, dt = np.array(p["q"]), np.array(p["qd"]), p["dt"]
        for _ in range(50):  # warm up
            scene.verify(q, qd, dt)
        py_ns = []
        for _ in range(a.iters):
            t0 = time.perf_counter_ns()
            scene.verify(q, qd, dt)
            py_ns.append(time.perf_counter_ns() - t0)
        rust_ns = scene._bench_verify(q, qd, dt, a.iters)
        py_us, rust_us = statistics.median(py_ns) / 1e3, statistics.median(rust_ns) / 1e3
        label = f"{i} ({'safe' if scene.verify(q, qd, dt).safe else 'refused'}, {len(q) - 1} steps)"
        print(f"{label:<28} {py_us:>10.1f} {rust_us:>10.1f} {py_us - rust_us:>12.1f}")


if __name__ == "__main__":
    main()
