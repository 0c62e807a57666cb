"""A certified safety filter around a LeRobot policy, in pure Python over :mod:`rail`.

``SafePolicy(policy, filter, state_fn)`` wraps anything with LeRobot's policy methods
(``predict_action_chunk(batch)``, ``select_action(batch)``, ``reset()``): every chunk the
policy predicts goes through ``filter.filter`` (a :class:`rail.ArmFilter` or
:class:`rail.MazeFilter`) before it enters
the action queue, and ``select_action`` keeps LeRobot's contract, one action (batch, action
dim) per call, a new chunk when the queue is empty. PyTorch tensors in and out (same dtype
and device as the policy's), NumPy arrays in and out otherwise; torch is never imported by
this module, only used when the policy hands it tensors.

    policy = DiffusionPolicy.from_pretrained(...)           # any LeRobot policy
    safe = SafePolicy(policy, rail.ArmFilter(scene, dt=0.05, action_horizon=8),
                      state_fn=lambda batch: (batch["observation.state"][0, :7],
                                              batch["observation.state"][0, 7:14]))
    safe.reset()
    action = safe.select_action(batch)                      # as policy.select_action
"""

from __future__ import annotations

from collections import deque
from typing import Any, Callable

import numpy as np

__all__ = ["SafePolicy"]


def _is_tensor(x: Any) -> bool:
    return type(x).__module__.split(".")[0] == "torch" and hasattr(x, "detach")


def _to_numpy(x: Any, field: str) -> np.ndarray:
    if _is_tensor(x):
        x = x.detach().to("cpu").double().numpy()
    try:
        return np.asarray(x, dtype=np.float64)
    except (TypeError, ValueError) as e:
        raise ValueError(f"{field}: expected an array of numbers ({e})") from None


def _like(out: np.ndarray, ref: Any) -> Any:
    """``out`` as the type of ``ref``: a torch tensor with ref's dtype and device, else NumPy."""
    if _is_tensor(ref):
        import torch  # already imported by whoever made `ref`

        return torch.from_numpy(np.ascontiguousarray(out)).to(dtype=ref.dtype, device=ref.device)
    return out


class SafePolicy:
    """``policy`` filtered by ``filter`` (a :class:`rail.ArmFilter` or :class:`rail.MazeFilter`).

    ``state_fn(batch)``: the robot's measured state in the batch the policy is given (arrays
    or tensors): a tuple ``(q, qd)`` of joint positions and velocities for an ArmFilter, the
    array ``[x, y, vx, vy]`` for a MazeFilter. ``joints``: which columns of the policy's
    action the filter sees (a slice or index list; default all: joint positions for an arm,
    the two forces for the maze); other columns (a gripper) pass through from the policy's
    chunk, also when the filter replaces the rest.
    Batches must hold one environment (batch size 1): the filter guards one robot.

    Attributes after a chunk: ``last_info`` (the filter's info dict), ``interventions``
    (chunks whose head the filter replaced since construction), ``chunks``.
    Other attributes (``config``, ``to``, ...) are the wrapped policy's.
    """

    def __init__(self, policy: Any, filter: Any, state_fn: Callable[[Any], Any], joints: Any = None):
        for name in ("predict_action_chunk", "reset"):
            if not callable(getattr(policy, name, None)):
                raise ValueError(f"policy: has no method {name}() (expected a LeRobot policy)")
        if not callable(state_fn):
            raise ValueError("state_fn: must be callable: state_fn(batch) -> (q, qd) or state")
        self.policy = policy
        self.filter = filter
        self.state_fn = state_fn
        self.joints = slice(None) if joints is None else joints
        self._queue: deque[Any] = deque()
        self._needs_reset = True
        self.last_info: dict[str, Any] | None = None
        self.interventions = 0
        self.chunks = 0

    def __getattr__(self, name: str) -> Any:
        # Only called for attributes not found on SafePolicy itself.
        if name == "policy":
            raise AttributeError(name)
        return getattr(self.policy, name)

    def reset(self) -> None:
        """Reset the policy (LeRobot: at each episode start) and empty the action queue; the
        filter is reset from the state of the next batch."""
        self.policy.reset()
        self._queue.clear()
        self._needs_reset = True

    def _state(self, batch: Any) -> tuple[np.ndarray, ...]:
        st = self.state_fn(batch)
        if isinstance(st, tuple):  # (q, qd) for an ArmFilter
            return tuple(_to_numpy(x, f"state_fn[{i}]").reshape(-1) for i, x in enumerate(st))
        return (_to_numpy(st, "state_fn").reshape(-1),)  # [x, y, vx, vy] for a MazeFilter

    def predict_action_chunk(self, batch: Any, **kwargs: Any) -> Any:
        """The policy's chunk, filtered: (1, action_horizon, action_dim) (or without the
        batch axis if the policy gives none), the policy's head if the filter certified it,
        else the stored backup plan's next targets."""
        chunk = self.policy.predict_action_chunk(batch, **kwargs)
        a = _to_numpy(chunk, "predict_action_chunk")
        batched = a.ndim == 3
        if batched:
            if a.shape[0] != 1:
                raise ValueError(f"predict_action_chunk: batch size must be 1 (one robot), got shape {a.shape}")
            a = a[0]
        if a.ndim != 2:
            raise ValueError(f"predict_action_chunk: expected shape (1, horizon, action_dim), got {a.shape}")
        state = self._state(batch)
        plan = a[:, self.joints]
        if self._needs_reset:
            self.filter.reset(*state)
            self._needs_reset = False
        actions, info = self.filter.filter(*state, plan)
        out = a[: actions.shape[0]].copy()
        out[:, self.joints] = actions
        self.last_info = info
        self.chunks += 1
        self.interventions += int(info["intervened"])
        if batched:
            out = out[None]
        return _like(out, chunk)

    def _observe(self, batch: Any) -> None:
        """Keep a LeRobot policy's observation history filled, as its own ``select_action``
        does (LeRobot's ``predict_action_chunk`` reads ``policy._queues`` and fills nothing):
        every observation key the policy queues is appended, the first one repeated until
        the queue is full (``lerobot.policies.utils.populate_queues``); images are stacked
        into ``observation.images`` first, as LeRobot does."""
        queues = getattr(self.policy, "_queues", None)
        if not isinstance(queues, dict) or not isinstance(batch, dict):
            return
        image_features = getattr(getattr(self.policy, "config", None), "image_features", None)
        if image_features:
            import torch  # the batch holds tensors: torch is already imported

            batch = dict(batch)
            batch["observation.images"] = torch.stack([batch[k] for k in image_features], dim=-4)
        for key, value in batch.items():
            q = queues.get(key)
            if key == "action" or q is None or not hasattr(q, "maxlen"):
                continue
            q.append(value)
            while q.maxlen is not None and len(q) < q.maxlen:
                q.append(value)

    def select_action(self, batch: Any, **kwargs: Any) -> Any:
        """One action (1, action_dim) per call, as LeRobot's ``select_action``: the policy's
        observation history is updated, and a filtered chunk is predicted when the queue is
        empty."""
        self._observe(batch)
        if not self._queue:
            chunk = self.predict_action_chunk(batch, **kwargs)
            if chunk.ndim == 2:
                chunk = chunk[None]
            self._queue.extend(chunk[:, i] for i in range(chunk.shape[1]))
        return self._queue.popleft()
