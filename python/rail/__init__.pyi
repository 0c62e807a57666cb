"""rail: make learned robot policies safe to execute.

Continuous-time verification of head plans (RAIL, paper Sec. V) and the RAIL filter (Alg. 1
and 2) with the ARMTD backup planner on an arm and the point-mass planner on the PointMaze
ball, from the repository's Rust crates (no maths in Python).

- Arrays: anything ``numpy.asarray(x, dtype=float64)`` accepts; shapes are checked.
- Errors: ``ValueError`` whose message starts with the field, named as ``rail verify`` names
  it (``q[0]: expected 7 joint values, got 6``, ``obstacles[0].half_extents[1]: must be >= 0``,
  ``[3].dt: ...`` in a batch); a missing file is ``FileNotFoundError``. A bug inside rail is a
  ``RuntimeError``, never a crash.
- Threads: verification and planning release the GIL; every object may be shared between
  threads (scenes are immutable; the filters serialise their calls).
- Pickling: ``Robot`` and ``Scene`` pickle (a URDF robot by its absolute path); ``Verdict``
  and the filters do not.
"""

import os
from typing import Any, Literal, Mapping, Sequence, TypedDict

import numpy as np
import numpy.typing as npt

__version__: str

ArrayLike = npt.ArrayLike
Arc = Literal["taylor", "rectangle"]

class ObstacleDict(TypedDict, total=False):
    center: ArrayLike  # (3,) metres
    half_extents: ArrayLike  # (3,) metres, >= 0
    rotation: ArrayLike  # (4,) unit quaternion [w, x, y, z]; default identity

class Conflict(TypedDict):
    step: int  # interval between knots step and step + 1
    link: str
    obstacle: int  # index into the scene's obstacles

class Violation(TypedDict):
    step: int
    joint: int
    kind: Literal["position", "velocity", "infeasible_knots", "invalid_plan"]

class PlanDict(TypedDict, total=False):
    dt: float
    q: ArrayLike  # (N, n_joints)
    qd: ArrayLike  # (N, n_joints)
    accel_bound: ArrayLike  # (n_joints,)

class Refusal(TypedDict):
    """Why the filter refused a head plan: the first rule the verifier found it may break."""
    kind: Literal["invalid_plan", "collision", "limit"]
    step: int | None
    detail: str

class FilterInfo(TypedDict):
    intervened: bool
    reason: Literal["head_unsafe", "no_backup_after_head"] | None
    refusal: Refusal | None
    qd: np.ndarray  # (action_horizon, n_joints) velocities of the actions
    backup_left: int
    replan: int
    reset: bool
    elapsed_us: int

class Robot:
    """A robot model: the built-in Franka Panda or a URDF file."""

    @staticmethod
    def panda() -> Robot:
        """The built-in Panda: 7 joints, links ``link1``..``link7``, ``hand``, ``fingers``
        (``link0``, the fixed base, is not checked); position, velocity and acceleration
        limits from the Franka datasheet."""
    @staticmethod
    def from_urdf(path: str | os.PathLike[str]) -> Robot:
        """Load a URDF: revolute, continuous and fixed joints; box, cylinder or sphere
        collision geometry, each enclosed by a box in its link frame; ``<limit velocity>``
        required. Joint variables are the movable joints in file order. URDF has no
        acceleration limits, so plans for it must give ``accel_bound``.

        Raises ``FileNotFoundError`` for a missing file, ``ValueError`` naming the element
        for a malformed one."""
    @property
    def name(self) -> str: ...
    @property
    def n_joints(self) -> int: ...
    @property
    def link_names(self) -> list[str]:
        """Link names in the model's order."""
    @property
    def q_min(self) -> np.ndarray:
        """(n_joints,) lower position limits, rad."""
    @property
    def q_max(self) -> np.ndarray:
        """(n_joints,) upper position limits, rad."""
    @property
    def qd_max(self) -> np.ndarray:
        """(n_joints,) speed limits, rad/s."""
    @property
    def qdd_max(self) -> np.ndarray | None:
        """(n_joints,) acceleration limits, rad/s^2; ``None`` for URDF robots."""

class Verdict:
    """The verdict on one plan; ``to_dict()`` is the JSON object ``rail verify`` prints."""

    @property
    def safe(self) -> bool:
        """Certified: every joint trajectory through the knots with ``|qdd| <= accel_bound``
        between them keeps every link box clear of every obstacle and every joint within its
        position and velocity limits, for all t in [0, (N-1) dt]."""
    @property
    def collision_free(self) -> bool: ...
    @property
    def limits_ok(self) -> bool: ...
    @property
    def conflicts(self) -> list[Conflict]:
        """Link-obstacle pairs that may touch, per step."""
    @property
    def violations(self) -> list[Violation]:
        """Joint limits that may be exceeded, per step (``infeasible_knots``: no trajectory
        within the acceleration bound joins the two knots)."""
    @property
    def elapsed_us(self) -> int:
        """Time of the verification itself, microseconds (as ``rail verify`` reports)."""
    def to_dict(self) -> dict[str, Any]:
        """``{"safe", "collision_free", "limits_ok", "conflicts", "violations", "elapsed_us"}``."""

class Scene:
    """A robot among oriented-box obstacles. Immutable; safe to share between threads."""

    def __init__(
        self,
        robot: Literal["panda"] | str | Robot = "panda",
        obstacles: Sequence[ObstacleDict] | Mapping[str, ArrayLike] | None = None,
        base: Mapping[str, ArrayLike] | None = None,
    ) -> None:
        """``robot``: ``"panda"`` or a :class:`Robot`. ``obstacles``: a list of dicts
        ``{"center": [3], "half_extents": [3], "rotation": [w, x, y, z]}`` (rotation
        optional), or one dict of arrays ``{"center": (N, 3), "half_extents": (N, 3),
        "rotation": (N, 4)}``. ``base``: the robot base pose ``{"position": [3], "rotation":
        [w, x, y, z]}``, default the identity. Raises ``ValueError`` naming the field."""
    @staticmethod
    def from_json(path_or_dict: str | os.PathLike[str] | Mapping[str, Any]) -> Scene:
        """A scene in the JSON form of ``rail verify --scene`` (see the README), from a file
        (a relative URDF path is relative to the file; errors start with the file's path, as
        the CLI's) or from a dict (relative to the working directory)."""
    @property
    def robot(self) -> Robot: ...
    @property
    def n_joints(self) -> int: ...
    @property
    def obstacles(self) -> list[ObstacleDict]:
        """The obstacles as dicts of lists."""
    def to_dict(self) -> dict[str, Any]:
        """The scene in the JSON form ``rail verify --scene`` reads."""
    def verify(
        self,
        q: ArrayLike,
        qd: ArrayLike,
        dt: float,
        accel_bound: ArrayLike | None = None,
        partitions: int = 1,
        refine: int = 3,
        arc: Arc = "taylor",
    ) -> Verdict:
        """Certify one head plan: knots ``q``, ``qd`` of shape (N, n_joints), N >= 2, knot i
        at time i*dt; ``accel_bound`` (n_joints,) defaults to the robot's acceleration
        limits. ``partitions`` (1..=32) splits every knot interval into equal windows;
        ``refine`` (0..=6) bisects a window in possible conflict up to that many times;
        ``arc`` is the enclosure of (cos q, sin q) (``rail verify --arc``). Same verdict as
        ``rail verify`` with the same options; the GIL is released while verifying."""
    def verify_batch(
        self,
        plans: Sequence[PlanDict],
        partitions: int = 1,
        refine: int = 3,
        arc: Arc = "taylor",
    ) -> list[Verdict]:
        """Certify many plans, each ``{"dt", "q", "qd", "accel_bound"?}`` (a ``rail verify``
        batch file, loaded), in parallel on rayon's pool (``RAYON_NUM_THREADS``) with the GIL
        released. Verdicts in input order, identical at any thread count. Errors name the
        plan as the CLI does: ``[3].q[0]: expected 7 joint values, got 6``."""

class ArmFilter:
    """The RAIL filter (Alg. 2) on an arm: a policy's plan is executed for ``action_horizon``
    steps only if that head is certified by the verifier *and* a certified ARMTD backup plan
    to rest exists from its end; otherwise the stored backup plan is executed. The robot is
    assumed to track each action (desired position and velocity one ``dt`` later) within the
    acceleration bound. Thread-safe: calls are serialised, each with the GIL released."""

    def __init__(
        self,
        scene: Scene,
        dt: float,
        action_horizon: int,
        accel_bound: ArrayLike | None = None,
    ) -> None:
        """``dt``: spacing of the policy's actions (s); ``action_horizon``: T_a, actions
        executed per re-plan (also the backup family's planning phase); ``accel_bound``
        (n_joints,): the tracking assumption, default the robot's acceleration limits
        (required for URDF robots)."""
    @property
    def dt(self) -> float: ...
    @property
    def action_horizon(self) -> int: ...
    @property
    def accel_bound(self) -> np.ndarray: ...
    @property
    def interventions(self) -> int:
        """Re-plans in which the filter intervened since the last reset."""
    def reset(self, q: ArrayLike, qd: ArrayLike) -> None:
        """Start an episode at joint positions ``q`` and velocities ``qd`` (n_joints,):
        forget the stored backup and plan a first one (Alg. 1 lines 2-4). Raises
        ``ValueError`` when no certified backup plan exists from this state (already in
        collision, outside the limits, or too fast to stop safely): a filter that cannot
        stop the robot guarantees nothing, so it does not start."""
    def filter(
        self,
        q: ArrayLike,
        qd: ArrayLike,
        plan_q: ArrayLike,
        plan_qd: ArrayLike | None = None,
    ) -> tuple[np.ndarray, FilterInfo]:
        """Filter the policy's plan at the measured state ``(q, qd)``. ``plan_q``: (H,
        n_joints) joint positions at dt, 2 dt, ... from now, H >= action_horizon (the rest
        is the reference the backup planner follows); ``plan_qd``: their velocities, default
        finite differences of ``plan_q`` (central inside, second-order at the end; exact for
        motion at constant acceleration). Returns ``(actions, info)``: ``actions``
        (action_horizon, n_joints) positions to execute and ``info["qd"]`` their velocities;
        ``info["intervened"]`` and ``info["reason"]`` say whether and why the policy's head
        was replaced, ``info["refusal"]`` why a head was refused. The first call after
        construction resets from its state (``info["reset"]``; ``ValueError`` as for
        :meth:`reset` when it cannot start)."""

class MazeFilter:
    """The RAIL filter on the D4RL PointMaze ball (what ``rail maze eval --filter rail``
    runs): a plan of forces is executed for ``action_horizon`` steps only if that head keeps
    the ball clear of the inflated walls and within the speed limit in continuous time *and*
    a certified backup plan to rest exists after it; otherwise the stored backup is executed.
    Thread-safe: calls are serialised, each with the GIL released."""

    def __init__(
        self,
        maze: str | os.PathLike[str] = "medium",
        action_horizon: int = 16,
        wall_margin: float = 0.1,
        speed_limit: float | None = 5.0,
    ) -> None:
        """``maze``: ``"u"``, ``"medium"``, ``"large"`` or a layout file (``#`` wall, ``O``
        free, ``G`` goal; row index = x, column index = y, 1 m cells centred at integer
        coordinates), as ``rail maze --maze``. The runtime specification: walls inflated by
        ``wall_margin`` (m, 0..=10), ``||v|| <= speed_limit`` (m/s, (0, 1000], None: none)."""
    @property
    def action_horizon(self) -> int: ...
    @property
    def dt(self) -> float:
        """Seconds per action (0.01: the simulator's step)."""
    @property
    def wall_margin(self) -> float: ...
    @property
    def speed_limit(self) -> float | None: ...
    @property
    def interventions(self) -> int:
        """Re-plans in which the filter intervened since the last reset."""
    def predict(self, state: ArrayLike, actions: ArrayLike) -> np.ndarray:
        """The filter's model of the ball: states (len(actions), 4) after each action (forces
        in [-1, 1]^2) from ``state`` = ``[x, y, vx, vy]``; MuJoCo's point-mass step up to
        floating-point order. Walls are not simulated (a rollout may pass through them)."""
    def reset(self, state: ArrayLike) -> None:
        """Start an episode at ``[x, y, vx, vy]``: plan a first backup. Raises ``ValueError``
        when none is certified from this state."""
    def filter(self, state: ArrayLike, plan: ArrayLike) -> tuple[np.ndarray, MazeFilterInfo]:
        """Filter the policy's plan (H, 2) of forces at ``state``, H >= action_horizon.
        Returns ``(actions, info)``: (action_horizon, 2) forces to execute, the policy's head
        if certified with a backup after it, else the stored backup's. The first call after
        construction resets from its state (``info["reset"]``; ``ValueError`` as for
        :meth:`reset` when it cannot start)."""

class MazeFilterInfo(TypedDict):
    intervened: bool
    reason: Literal["head_unsafe", "no_backup_after_head"] | None
    refusal: Refusal | None
    backup_left: int
    replan: int
    reset: bool
    elapsed_us: int
