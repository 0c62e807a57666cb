"""Bad input raises ValueError whose message starts with the field, named as `rail verify`
names it; where the CLI can be given the same input, its message contains Python's."""

import json
import re

import numpy as np
import pytest

import rail
from conftest import EXAMPLES, PANDA_HOME


def home(n=3):
    return np.array([PANDA_HOME] * n), np.zeros((n, 7))


def plan_cases():
    q, qd = home()
    nan = q.copy()
    nan[1, 2] = np.nan
    return [
        (dict(q=q[:, :6], qd=qd[:, :6], dt=0.05), "q[0]: expected 7 joint values, got 6"),
        (dict(q=q[0], qd=qd, dt=0.05), "q: expected a 2-D array (rows, columns), got shape (7,)"),
        (dict(q=q, qd=qd[:2], dt=0.05), "qd: 2 knots, but q has 3"),
        (dict(q=q[:1], qd=qd[:1], dt=0.05), "q: a plan needs at least 2 knots, got 1"),
        (dict(q=nan, qd=qd, dt=0.05), "q[1][2]: must be a finite number"),
        (dict(q=q, qd=qd, dt=0.0), "dt: must be a finite number > 0, got 0"),
        (dict(q=q, qd=qd, dt=float("inf")), "dt: must be a finite number > 0, got inf"),
        (dict(q=q, qd=qd, dt="0.05"), "dt: expected a number, got str"),
        (dict(q=q, qd=qd, dt=0.05, accel_bound=[1.0] * 6), "accel_bound: expected 7 values, got 6"),
        (dict(q=q, qd=qd, dt=0.05, accel_bound=[1, 1, -1, 1, 1, 1, 1]), "accel_bound[2]: must be a finite number > 0"),
        (dict(q=[[0.0] * 7, [0.0] * 6], qd=qd[:2], dt=0.05), "q: expected an array of numbers"),
        (dict(q="abc", qd=qd, dt=0.05), "q: expected an array of numbers, got str"),
        (dict(q=q, qd=qd, dt=0.05, partitions=0), "partitions: must be in 1..=32, got 0"),
        (dict(q=q, qd=qd, dt=0.05, partitions=2.5), "partitions: expected an integer in 1..=32"),
        (dict(q=q, qd=qd, dt=0.05, refine=7), "refine: must be in 0..=6, got 7"),
        (dict(q=q, qd=qd, dt=0.05, arc="circle"), 'arc: must be "taylor" or "rectangle", got "circle"'),
    ]


@pytest.mark.parametrize("kwargs,msg", plan_cases())
def test_verify_names_the_field(kwargs, msg):
    with pytest.raises(ValueError) as e:
        rail.Scene().verify(**kwargs)
    assert str(e.value).startswith(msg), str(e.value)


def test_plan_errors_are_the_clis(rail_verify, tmp_path):
    q, qd = home()
    bad = [
        {"dt": 0.05, "q": q.tolist(), "qd": qd.tolist()},
        {"dt": 0.05, "q": q[:, :6].tolist(), "qd": qd[:, :6].tolist()},
    ]
    (tmp_path / "plans.json").write_text(json.dumps(bad))
    stderr = rail_verify(EXAMPLES / "panda_scene.json", tmp_path / "plans.json", expect_error=True)
    with pytest.raises(ValueError) as e:
        rail.Scene.from_json(EXAMPLES / "panda_scene.json").verify_batch(bad)
    assert str(e.value) == "[1].q[0]: expected 7 joint values, got 6"
    assert str(e.value) in stderr
    for plans, msg in [
        ([{"dt": 0.05, "q": q}], "[0].qd: missing field"),
        ([{"dt": 0.05, "q": q, "qd": qd, "speed": 1}], "[0].speed: unknown field"),
        ([(q, qd, 0.05)], "[0]: expected a dict"),
        ({"dt": 0.05}, "plans: expected a list of plan dicts"),
    ]:
        with pytest.raises(ValueError, match=re.escape(msg)):
            rail.Scene().verify_batch(plans)


SCENE_CASES = [
    (dict(obstacles=[{"center": [0, 0, 0], "half_extents": [0.1, -0.1, 0.1]}]), "obstacles[0].half_extents[1]: must be >= 0", True),
    (dict(obstacles=[{"center": [0, 0, float("nan")], "half_extents": [0.1, 0.1, 0.1]}]), "obstacles[0].center[2]: must be a finite number", False),
    (dict(obstacles=[{"center": [0, 0, 0], "half_extents": [0.1] * 3, "rotation": [0, 0, 0, 0]}]), "obstacles[0].rotation:", True),
    (dict(obstacles=[{"center": [0, 0], "half_extents": [0.1] * 3}]), "obstacles[0].center: expected 3 values, got shape (2,)", False),
    (dict(obstacles=[{"center": [0, 0, 0]}]), "obstacles[0].half_extents: missing field", False),
    (dict(obstacles=[{"center": [0, 0, 0], "half_extents": [1, 1, 1], "colour": "red"}]), "obstacles[0].colour: unknown field", False),
    (dict(obstacles=[[0, 0, 0]]), "obstacles[0]: expected a dict", False),
    (dict(obstacles={"center": np.zeros((2, 3)), "half_extents": np.ones((3, 3))}), "obstacles.half_extents: 3 rows, but obstacles.center has 2", False),
    (dict(obstacles={"center": np.zeros((2, 2)), "half_extents": np.ones((2, 3))}), "obstacles.center: expected 3 columns, got shape (2, 2)", False),
    (dict(robot="ur5"), 'robot: unknown robot "ur5"', True),
    (dict(robot=3), 'robot: expected "panda" or a rail.Robot', False),
    (dict(base={"position": [0, 0, float("inf")]}), "base.position[2]: must be a finite number", False),
    (dict(base={"rotation": [0, 0, 0, 0]}), "base.rotation:", True),
]


@pytest.mark.parametrize("kwargs,msg,json_ok", SCENE_CASES)
def test_scene_names_the_field(kwargs, msg, json_ok, rail_verify, tmp_path):
    with pytest.raises(ValueError) as e:
        rail.Scene(**kwargs)
    assert str(e.value).startswith(msg), str(e.value)
    if json_ok:
        # The same scene as a file: the CLI names the same field, Scene.from_json too.
        spec = {"robot": kwargs.get("robot", "panda"), "obstacles": kwargs.get("obstacles", [])}
        if "base" in kwargs:
            spec["base"] = kwargs["base"]
        path = tmp_path / "scene.json"
        path.write_text(json.dumps(spec))
        stderr = rail_verify(path, EXAMPLES / "panda_plan.json", expect_error=True)
        with pytest.raises(ValueError) as e2:
            rail.Scene.from_json(path)
        assert str(e2.value).startswith(f"{path}: {msg}")
        assert str(e2.value) in stderr
        assert str(e.value) in stderr


def test_from_json_parse_errors_are_the_clis(rail_verify, tmp_path):
    path = tmp_path / "scene.json"
    path.write_text(json.dumps({"robot": "panda", "obstacles": [{"center": [0, 0], "half_extents": [1, 1, 1]}]}))
    stderr = rail_verify(path, EXAMPLES / "panda_plan.json", expect_error=True)
    with pytest.raises(ValueError) as e:
        rail.Scene.from_json(path)
    assert str(e.value).startswith(f"{path}: obstacles[0].center")
    assert str(e.value) in stderr
    with pytest.raises(ValueError, match=re.escape("obstacles[0].center")):
        rail.Scene.from_json({"robot": "panda", "obstacles": [{"center": [0, 0], "half_extents": [1, 1, 1]}]})
    with pytest.raises(FileNotFoundError):
        rail.Scene.from_json(tmp_path / "missing.json")
    with pytest.raises(FileNotFoundError):
        rail.Robot.from_urdf(tmp_path / "missing.urdf")
    (tmp_path / "bad.urdf").write_text("<robot><link name='a'/>")
    with pytest.raises(ValueError, match="not valid XML"):
        rail.Robot.from_urdf(tmp_path / "bad.urdf")


def test_urdf_robot_needs_an_accel_bound(tmp_path):
    from test_verify import URDF

    (tmp_path / "two.urdf").write_text(URDF)
    s = rail.Scene(rail.Robot.from_urdf(tmp_path / "two.urdf"))
    with pytest.raises(ValueError, match=re.escape('accel_bound: required: robot "two" has no acceleration limits')):
        s.verify([[0.0], [0.0]], [[0.0], [0.0]], 0.1)
    assert s.verify([[0.0], [0.0]], [[0.0], [0.0]], 0.1, accel_bound=[1.0]).safe


def test_filter_names_the_field():
    s = rail.Scene()
    q, qd = np.array(PANDA_HOME), np.zeros(7)
    for kwargs, msg in [
        (dict(dt=0.0, action_horizon=8), "dt: must be a finite number > 0"),
        (dict(dt=0.05, action_horizon=0), "action_horizon: must be in 1..=10000, got 0"),
        (dict(dt=0.05, action_horizon=8, accel_bound=[1.0] * 3), "accel_bound: expected 7 values"),
        (dict(dt=0.05, action_horizon=8, accel_bound=[1.0] * 6 + [0.0]), "accel_bound[6]: must be a finite number > 0"),
    ]:
        with pytest.raises(ValueError) as e:
            rail.ArmFilter(s, **kwargs)
        assert str(e.value).startswith(msg), str(e.value)
    f = rail.ArmFilter(s, 0.05, 8)
    plan = np.tile(q, (16, 1))
    bad_plan = plan.copy()
    bad_plan[3, 1] = np.nan
    for args, msg in [
        ((q[:6], qd, plan), "q: expected 7 values, got shape (6,)"),
        ((q, qd * np.nan, plan), "qd[0]: must be a finite number"),
        ((q, qd, plan[:7]), "plan_q: expected at least 8 rows (the action horizon), got 7"),
        ((q, qd, plan[:, :6]), "plan_q: expected 7 columns, got shape (16, 6)"),
        ((q, qd, bad_plan), "plan_q[3][1]: must be a finite number"),
        ((q, qd, plan, plan[:5]), "plan_qd: 5 rows, but plan_q has 16"),
    ]:
        with pytest.raises(ValueError) as e:
            f.filter(*args)
        assert str(e.value).startswith(msg), str(e.value)
    with pytest.raises(ValueError, match=re.escape("q: expected 7 values")):
        f.reset(q[:3], qd)
