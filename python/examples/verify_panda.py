#!/usr/bin/env python3
"""The README's Panda scene through Python: the same verdicts as

    rail verify --scene examples/panda_scene.json --plan examples/panda_plans_batch.json

then the same scene built in Python and one plan verified from NumPy arrays, and the RAIL
filter replacing the second plan's head (the hand lowered into the table) by a backup plan.

    python python/examples/verify_panda.py
"""

import json
from pathlib import Path

import numpy as np

import rail

EXAMPLES = Path(__file__).resolve().parents[2] / "examples"

scene = rail.Scene.from_json(EXAMPLES / "panda_scene.json")
plans = json.loads((EXAMPLES / "panda_plans_batch.json").read_text())
for i, v in enumerate(scene.verify_batch(plans)):
    links = sorted({c["link"] for c in v.conflicts})
    print(f"plan {i}: safe={v.safe} collision_free={v.collision_free} limits_ok={v.limits_ok} "
          f"conflicts={len(v.conflicts)} {links} steps {sorted({c['step'] for c in v.conflicts})} ({v.elapsed_us} us)")

# The same scene in Python: a table and a rotated post, plus the README's other two boxes.
scene2 = rail.Scene("panda", obstacles=[
    {"center": [0.5, 0.0, -0.05], "half_extents": [0.6, 0.6, 0.05]},
    {"center": [0.55, 0.35, 0.25], "half_extents": [0.1, 0.1, 0.25], "rotation": [0.9238795, 0, 0, 0.3826834]},
    {"center": [0.6, -0.4, 0.15], "half_extents": [0.08, 0.08, 0.15]},
    {"center": [-0.5, 0.35, 0.4], "half_extents": [0.05, 0.15, 0.4]},
])
q, qd = np.array(plans[1]["q"]), np.array(plans[1]["qd"])
v = scene2.verify(q, qd, dt=0.05)
print("plan 1 again, as arrays:", v)

# The filter: the second plan as a policy's proposal, T_a = 8 of its 16 steps.
f = rail.ArmFilter(scene2, dt=0.05, action_horizon=8)
f.reset(q[0], qd[0])  # raises ValueError if no certified backup exists from here
actions, info = f.filter(q[0], qd[0], q[1:])
print(f"filter: intervened={info['intervened']} reason={info['reason']} ({info['elapsed_us']} us)")
exec_v = scene2.verify(np.vstack([q[0], actions]), np.vstack([qd[0], info["qd"]]), dt=0.05)
print("executed actions certified:", exec_v.safe)
