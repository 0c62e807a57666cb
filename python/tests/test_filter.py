"""rail.ArmFilter: rail-filter's RailFilter over rail-arm's model (verifier + ARMTD)."""

import numpy as np

import rail
from conftest import PANDA_HOME

DT, TA = 0.05, 8
DIVE_START = [0.0, 0.2, 0.0, -2.6, 0.0, 1.9, 0.785398163397]
DIVE_END = [0.0, 1.0, 0.0, -2.6, 0.0, 2.22, 0.785398163397]
TABLE = [{"center": [0.5, 0.0, -0.05], "half_extents": [0.6, 0.6, 0.05]}]


def scene():
    return rail.Scene(obstacles=TABLE)


def smooth_plan(q0, delta, steps=32):
    """Rest-to-rest motion by `delta` over `steps` knots (a smoothstep)."""
    s = np.arange(1, steps + 1) / steps
    return q0 + np.outer(3 * s**2 - 2 * s**3, delta)


def test_a_safe_head_passes_unchanged():
    f = rail.ArmFilter(scene(), DT, TA)
    q = np.array(PANDA_HOME)
    f.reset(q, np.zeros(7))
    plan = smooth_plan(q, [0.3, 0, 0, 0, 0, 0, 0])
    actions, info = f.filter(q, np.zeros(7), plan)
    assert actions.shape == (TA, 7) and actions.dtype == np.float64
    assert not info["intervened"] and info["reason"] is None and not info["reset"]
    np.testing.assert_array_equal(actions, plan[:TA])
    # Velocities: central differences of the knots (q, plan[0], plan[1], ...).
    knots = np.vstack([q, plan])
    np.testing.assert_allclose(info["qd"], (knots[2:TA + 2] - knots[:TA]) / (2 * DT))
    assert info["backup_left"] > 0 and info["elapsed_us"] > 0


def test_a_plan_into_the_table_is_replaced_and_the_robot_stops_safely():
    sc = scene()
    f = rail.ArmFilter(sc, DT, TA)
    # The README's second plan (examples/panda_plans_batch.json): the hand into the table.
    q, qd = np.array(DIVE_START), np.zeros(7)
    f.reset(q, qd)
    dive = np.array(DIVE_END) - q
    reasons = []
    for _ in range(12):
        plan = smooth_plan(q, dive, steps=24)
        # The policy's own head is unsafe once it reaches the table.
        actions, info = f.filter(q, qd, plan)
        reasons.append(info["reason"])
        # Whatever is executed is certified from the current state.
        v = sc.verify(np.vstack([q, actions]), np.vstack([qd, info["qd"]]), DT)
        assert v.safe, (v.conflicts, v.violations)
        q, qd = actions[-1], info["qd"][-1]
    assert "head_unsafe" in reasons or "no_backup_after_head" in reasons
    assert f.interventions == sum(r is not None for r in reasons) > 0
    # The policy kept pushing; the filter brought the arm to rest short of the table.
    assert np.all(qd == 0)
    # Unfiltered, the policy's goal is in the table.
    end = np.array(DIVE_END)
    assert not sc.verify([end, end], np.zeros((2, 7)), DT).collision_free


def test_first_filter_call_resets_from_its_state():
    f = rail.ArmFilter(scene(), DT, TA)
    q = np.array(PANDA_HOME)
    _, info = f.filter(q, np.zeros(7), np.tile(q, (TA, 1)))
    assert info["reset"] and not info["intervened"] and info["replan"] == 0
    _, info = f.filter(q, np.zeros(7), np.tile(q, (TA, 1)))
    assert not info["reset"] and info["replan"] == 1
    f.reset(q, np.zeros(7))
    _, info = f.filter(q, np.zeros(7), np.tile(q, (TA, 1)))
    assert info["replan"] == 0


def test_given_velocities_are_used():
    f = rail.ArmFilter(scene(), DT, 2)
    q = np.array(PANDA_HOME)
    plan = np.tile(q, (4, 1))
    # Given velocities (at rest) are the actions' velocities.
    plan_qd = np.zeros((4, 7))
    actions, info = f.filter(q, np.zeros(7), plan, plan_qd)
    np.testing.assert_array_equal(info["qd"], plan_qd[:2])
    # 2 rad/s one step after rest needs 40 rad/s^2, over every joint's bound: refused.
    bad_qd = np.full((4, 7), 2.0)
    _, info = f.filter(q, np.zeros(7), plan, bad_qd)
    assert info["intervened"] and info["reason"] == "head_unsafe"
    assert info["refusal"]["kind"] == "invalid_plan" and info["refusal"]["step"] == 0
    assert "infeasible_knots" in info["refusal"]["detail"]


def test_accel_bound_defaults_to_the_robots_limits():
    s = scene()
    assert np.array_equal(rail.ArmFilter(s, DT, TA).accel_bound, s.robot.qdd_max)
    half = s.robot.qdd_max / 2
    f = rail.ArmFilter(s, DT, TA, accel_bound=half)
    assert np.array_equal(f.accel_bound, half) and f.dt == DT and f.action_horizon == TA
