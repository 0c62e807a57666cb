"""rail: make learned robot policies safe to execute.

Continuous-time verification of head plans (RAIL, paper Sec. V) and the RAIL filter with the
ARMTD backup planner, from the Rust crates of this repository. NumPy float64 arrays in and
out; errors are ``ValueError`` naming the field as ``rail verify`` names it; verification and
planning release the GIL. ``rail.lerobot.SafePolicy`` wraps a LeRobot policy.
"""

from ._rail import ArmFilter, MazeFilter, Robot, Scene, Verdict, __version__

__all__ = ["ArmFilter", "MazeFilter", "Robot", "Scene", "Verdict", "__version__"]
