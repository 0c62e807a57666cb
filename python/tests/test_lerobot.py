"""rail.lerobot.SafePolicy's contract, with a plain-Python policy that has LeRobot's method
names (select_action, predict_action_chunk, reset) and NumPy arrays; no torch needed."""

import sys

import numpy as np
import pytest

import rail
from conftest import PANDA_HOME

DT, TA, H = 0.05, 8, 24
TABLE = [{"center": [0.5, 0.0, -0.05], "half_extents": [0.6, 0.6, 0.05]}]


class FakePolicy:
    """A policy following one reference in time: a smoothstep by `delta` over 48 steps from
    the state it first saw, plus a gripper column; each chunk is the next H knots of it."""

    def __init__(self, delta):
        self.delta = np.asarray(delta, dtype=float)
        self.chunks = 0
        self.resets = 0
        self.q0 = None
        self.config = {"n_action_steps": TA}

    def reset(self):
        self.resets += 1
        self.q0 = None
        self.chunks = 0

    def predict_action_chunk(self, batch):
        if self.q0 is None:
            self.q0 = np.array(batch["observation.state"][0, :7])
        k = self.chunks * TA  # actions executed so far (one chunk per TA actions)
        self.chunks += 1
        s = np.minimum(np.arange(k + 1, k + H + 1) / 48, 1.0)
        joints = self.q0 + np.outer(3 * s**2 - 2 * s**3, self.delta)
        gripper = np.full((H, 1), 0.04)
        return np.hstack([joints, gripper])[None]  # (1, H, 8)

    def select_action(self, batch):  # LeRobot's own; SafePolicy must not use it
        raise AssertionError("SafePolicy must call predict_action_chunk, not select_action")


def batch_of(q, qd):
    return {"observation.state": np.concatenate([q, qd])[None]}


def state_fn(batch):
    s = batch["observation.state"][0]
    return s[:7], s[7:14]


def run(policy, steps, start=PANDA_HOME):
    scene = rail.Scene(obstacles=TABLE)
    safe = rail.lerobot.SafePolicy(policy, rail.ArmFilter(scene, DT, TA), state_fn, joints=slice(0, 7))
    safe.reset()
    q, qd = np.array(start), np.zeros(7)
    executed, velocities = [q], [qd]
    for _ in range(steps):
        a = safe.select_action(batch_of(q, qd))
        assert a.shape == (1, 8)
        assert a[0, 7] == 0.04  # the gripper column passes through
        qd = safe.last_info["qd"][(len(executed) - 1) % TA]
        q = a[0, :7]
        executed.append(q)
        velocities.append(qd)
    return safe, scene, np.array(executed), np.array(velocities)


import rail.lerobot  # noqa: E402  (after the helpers: the import itself is under test below)


def test_one_action_per_call_and_one_chunk_per_horizon():
    policy = FakePolicy([0.3, 0, 0, 0, 0, 0, 0])
    safe, _, executed, _ = run(policy, 3 * TA)
    assert policy.chunks == 3 and safe.chunks == 3
    assert policy.resets == 1
    assert safe.interventions == 0
    # Not intervening, the executed actions are the policy's heads.
    assert np.all(np.diff(executed[:, 0]) > 0)
    assert safe.config == policy.config  # attributes pass through


def test_unsafe_chunks_are_replaced_and_the_motion_is_certified():
    # The README's second plan (examples/panda_plans_batch.json): the hand into the table.
    start = np.array([0.0, 0.2, 0.0, -2.6, 0.0, 1.9, 0.785398163397])
    end = np.array([0.0, 1.0, 0.0, -2.6, 0.0, 2.22, 0.785398163397])
    policy = FakePolicy(end - start)
    safe, scene, executed, velocities = run(policy, 10 * TA, start)
    # Unfiltered, the policy's reference reaches the table.
    assert not scene.verify([end, end], np.zeros((2, 7)), DT).collision_free
    assert safe.interventions > 0
    assert safe.last_info["intervened"]
    # The whole executed motion (knots and their velocities) is certified, and it ends at rest.
    v = scene.verify(executed, velocities, DT)
    assert v.safe, (v.conflicts, v.violations)
    assert np.all(velocities[-1] == 0)


def test_reset_empties_the_queue_and_resets_the_filter():
    policy = FakePolicy([0.3, 0, 0, 0, 0, 0, 0])
    safe = rail.lerobot.SafePolicy(policy, rail.ArmFilter(rail.Scene(), DT, TA), state_fn)
    q, qd = np.array(PANDA_HOME), np.zeros(7)
    with pytest.raises(ValueError, match=r"plan_q: expected 7 columns, got shape \(24, 8\)"):
        # action dim 8 with joints=all: the filter refuses the plan's shape
        safe.select_action(batch_of(q, qd))
    safe = rail.lerobot.SafePolicy(policy, rail.ArmFilter(rail.Scene(), DT, TA), state_fn, joints=list(range(7)))
    safe.select_action(batch_of(q, qd))
    assert len(safe._queue) == TA - 1
    safe.reset()
    assert len(safe._queue) == 0 and policy.resets == 1 and policy.chunks == 0
    chunk = safe.predict_action_chunk(batch_of(q, qd))
    assert chunk.shape == (1, TA, 8)
    assert safe.last_info["replan"] == 0  # the filter was reset from this batch's state


def test_contract_errors():
    with pytest.raises(ValueError, match="policy: has no method predict_action_chunk"):
        rail.lerobot.SafePolicy(object(), None, state_fn)
    with pytest.raises(ValueError, match="state_fn: must be callable"):
        rail.lerobot.SafePolicy(FakePolicy([0] * 7), None, None)

    class Batched(FakePolicy):
        def predict_action_chunk(self, batch):
            return np.zeros((2, H, 7))

    safe = rail.lerobot.SafePolicy(Batched([0] * 7), rail.ArmFilter(rail.Scene(), DT, TA), state_fn)
    with pytest.raises(ValueError, match="batch size must be 1"):
        safe.select_action(batch_of(np.array(PANDA_HOME), np.zeros(7)))


def test_no_torch_import():
    if "torch" in sys.modules:
        pytest.skip("torch was imported by something else in this process")
    run(FakePolicy([0.1, 0, 0, 0, 0, 0, 0]), TA)
    assert "torch" not in sys.modules


def test_torch_tensors_in_and_out():
    torch = pytest.importorskip("torch")

    class TorchPolicy(FakePolicy):
        def predict_action_chunk(self, batch):
            b = {"observation.state": batch["observation.state"].numpy()}
            return torch.tensor(super().predict_action_chunk(b), dtype=torch.float32)

    safe = rail.lerobot.SafePolicy(TorchPolicy([0.2] + [0] * 6), rail.ArmFilter(rail.Scene(), DT, TA), state_fn,
                                   joints=slice(0, 7))
    a = safe.select_action({"observation.state": torch.tensor(batch_of(np.array(PANDA_HOME), np.zeros(7))["observation.state"])})
    assert isinstance(a, torch.Tensor) and a.dtype == torch.float32 and a.shape == (1, 8)


def test_lerobot_observation_queues_are_filled():
    """LeRobot's predict_action_chunk reads the observation history that its select_action
    fills (policy._queues); SafePolicy fills it the same way on every select_action."""
    from collections import deque

    class Queued(FakePolicy):
        def __init__(self, delta):
            super().__init__(delta)
            self.reset()

        def reset(self):
            super().reset()
            self._queues = {"observation.state": deque(maxlen=2), "action": deque(maxlen=TA)}

        def predict_action_chunk(self, batch):
            q = self._queues["observation.state"]
            assert len(q) == 2 and q[-1] is batch["observation.state"], "history not filled"
            return super().predict_action_chunk(batch)

    policy = Queued([0.2] + [0] * 6)
    safe = rail.lerobot.SafePolicy(policy, rail.ArmFilter(rail.Scene(), DT, TA), state_fn, joints=slice(0, 7))
    safe.reset()
    q, qd = np.array(PANDA_HOME), np.zeros(7)
    first = batch_of(q, qd)
    safe.select_action(first)
    hist = policy._queues["observation.state"]
    assert list(hist) == [first["observation.state"]] * 2  # the first observation repeated
    second = batch_of(q + 0.01, qd)
    safe.select_action(second)
    assert hist[0] is first["observation.state"] and hist[1] is second["observation.state"]
    assert len(policy._queues["action"]) == 0  # the action queue is SafePolicy's own
