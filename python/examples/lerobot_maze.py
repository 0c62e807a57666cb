#!/usr/bin/env python3
"""A LeRobot Diffusion Policy driving the PointMaze ball through rail.lerobot.SafePolicy.

Not part of CI (it needs torch and lerobot). The policy is LeRobot's own PyTorch
``DiffusionPolicy`` loaded with ``from_pretrained`` (by default the parity fixture the repo
ships, crates/rail-policy/tests/fixtures/lerobot-0.4: a small state-only model with perturbed,
untrained weights, so it does not reach goals; any LeRobot DP checkpoint with inputs
observation.state = [x, y, vx, vy] and observation.environment_state = [goal_x, goal_y] and
2-D force actions works). The ball moves by ``rail.MazeFilter.predict`` (MuJoCo's point-mass
step at 100 Hz); the ground truth is checked here, independently of the filter: after every
step, the ball (radius 0.1 m) against every wall cell inflated by the margin (exact circle
against box) and the speed limit. Prints the paper's metrics, filtered and unfiltered.

    python -m venv /tmp/lr && /tmp/lr/bin/pip install "lerobot==0.4.4" maturin
    PATH=/tmp/lr/bin:$PATH /tmp/lr/bin/pip install --no-build-isolation ./python
    /tmp/lr/bin/python python/examples/lerobot_maze.py --episodes 10
"""

import argparse
import time
from pathlib import Path

import numpy as np
import torch
from lerobot.policies.diffusion.modeling_diffusion import DiffusionPolicy

import rail
from rail.lerobot import SafePolicy

ROOT = Path(__file__).resolve().parents[2]
# D4RL MEDIUM_MAZE (rail-env's layout): row index = x, column index = y, 1 m cells.
MEDIUM = ["########", "#OO##OO#", "#OO#OOO#", "##OOO###", "#OO#OOO#", "#O#OO#O#", "#OOO#OG#", "########"]
RADIUS = 0.1


def violates(s, margin, speed_limit):
    """Ground truth: the ball touches an inflated wall cell, or exceeds the speed limit."""
    x, y = s[0], s[1]
    for i, row in enumerate(MEDIUM):
        for j, c in enumerate(row):
            if c != "#":
                continue
            lo_x, hi_x, lo_y, hi_y = i - 0.5 - margin, i + 0.5 + margin, j - 0.5 - margin, j + 0.5 + margin
            dx, dy = max(lo_x - x, 0.0, x - hi_x), max(lo_y - y, 0.0, y - hi_y)
            if dx * dx + dy * dy < RADIUS * RADIUS:
                return True
    return speed_limit is not None and float(np.hypot(s[2], s[3])) > speed_limit


def episode(policy, maze, rng, goal, max_steps, margin, speed_limit, success_radius=0.2):
    free = [(i, j) for i, row in enumerate(MEDIUM) for j, c in enumerate(row) if c != "#"]
    i, j = free[rng.integers(len(free))]
    s = np.array([i + rng.uniform(-0.1, 0.1), j + rng.uniform(-0.1, 0.1), 0.0, 0.0])
    policy.reset()
    violations, t0, filter_us, chunks = 0, time.perf_counter(), [], 0
    for step in range(max_steps):
        batch = {
            "observation.state": torch.tensor(s[None], dtype=torch.float32),
            "observation.environment_state": torch.tensor(np.array(goal)[None], dtype=torch.float32),
        }
        a = policy.select_action(batch)[0].double().numpy()
        if isinstance(policy, SafePolicy) and policy.chunks != chunks:
            chunks = policy.chunks
            filter_us.append(policy.last_info["elapsed_us"])
        s = maze.predict(s, a[None].clip(-1, 1))[-1]
        violations += violates(s, margin, speed_limit)
        if np.hypot(s[0] - goal[0], s[1] - goal[1]) <= success_radius:
            return True, violations, step + 1, time.perf_counter() - t0, filter_us
    return False, violations, max_steps, time.perf_counter() - t0, filter_us


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--checkpoint", default=str(ROOT / "crates/rail-policy/tests/fixtures/lerobot-0.4"))
    ap.add_argument("--episodes", type=int, default=10)
    ap.add_argument("--max-steps", type=int, default=1000, help="steps per episode (the RAIL paper's medium-maze limit; D4RL used 600)")
    ap.add_argument("--seed", type=int, default=1)
    a = ap.parse_args()
    torch.manual_seed(a.seed)
    dp = DiffusionPolicy.from_pretrained(a.checkpoint)
    dp.eval()
    ta = dp.config.n_action_steps
    maze = rail.MazeFilter("medium", action_horizon=ta, wall_margin=0.1, speed_limit=5.0)
    goal = [6.0, 6.0]
    for name, policy in [("none", dp), ("rail", SafePolicy(dp, maze, state_fn=lambda b: b["observation.state"][0]))]:
        rng = np.random.default_rng(a.seed)
        rows = [episode(policy, maze, rng, goal, a.max_steps, 0.1, 5.0) for _ in range(a.episodes)]
        steps = sum(r[2] for r in rows)
        succ = 100 * np.mean([r[0] for r in rows])
        col = 100 * sum(r[1] for r in rows) / steps
        ssucc = 100 * np.mean([r[0] and r[1] == 0 for r in rows])
        extra = ""
        if name == "rail":
            us = [u for r in rows for u in r[4]]
            extra = (f", interventions {policy.interventions} of {policy.chunks} chunks, filter step median "
                     f"{np.median(us):.0f} us, max {max(us)} us")
        print(f"filter {name}: Succ {succ:.1f} %  Col {col:.2f} %  SSucc {ssucc:.1f} %  "
              f"({a.episodes} episodes, {steps} steps, {sum(r[3] for r in rows):.1f} s{extra})")


if __name__ == "__main__":
    main()
