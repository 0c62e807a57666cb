"""Verdicts through Python are those `rail verify` prints (all fields but the timing)."""

import json

import numpy as np
import pytest

import rail
from conftest import EXAMPLES, PANDA_HOME, strip_time


def test_readme_batch_matches_the_cli(rail_verify):
    scene_path, plan_path = EXAMPLES / "panda_scene.json", EXAMPLES / "panda_plans_batch.json"
    cli = strip_time(rail_verify(scene_path, plan_path))
    scene = rail.Scene.from_json(scene_path)
    plans = json.loads(plan_path.read_text())
    got = [strip_time(v.to_dict()) for v in scene.verify_batch(plans)]
    assert got == cli
    # The README's claim: the first is certified, the second hits the table (obstacle 0).
    assert got[0]["safe"] and not got[1]["safe"]
    assert {c["obstacle"] for c in got[1]["conflicts"]} == {0}
    # One at a time, as arrays.
    for p, want in zip(plans, cli):
        v = scene.verify(np.array(p["q"]), np.array(p["qd"]), p["dt"])
        assert strip_time(v.to_dict()) == want
        assert (v.safe, v.collision_free, v.limits_ok) == (want["safe"], want["collision_free"], want["limits_ok"])
        assert v.conflicts == want["conflicts"] and v.violations == want["violations"]
        assert isinstance(v.elapsed_us, int) and v.elapsed_us >= 0


def test_readme_single_plan_matches_the_cli(rail_verify):
    cli = strip_time(rail_verify(EXAMPLES / "panda_scene.json", EXAMPLES / "panda_plan.json"))
    p = json.loads((EXAMPLES / "panda_plan.json").read_text())
    v = rail.Scene.from_json(EXAMPLES / "panda_scene.json").verify(p["q"], p["qd"], p["dt"], p.get("accel_bound"))
    assert strip_time(v.to_dict()) == cli


def test_scene_built_in_python_equals_the_json_scene():
    spec = json.loads((EXAMPLES / "panda_scene.json").read_text())
    plans = json.loads((EXAMPLES / "panda_plans_batch.json").read_text())
    from_file = rail.Scene.from_json(EXAMPLES / "panda_scene.json")
    from_dict = rail.Scene.from_json(spec)
    direct = rail.Scene("panda", obstacles=spec["obstacles"], base=spec["base"])
    robot_obj = rail.Scene(rail.Robot.panda(), obstacles=spec["obstacles"], base=spec["base"])
    # The (N, 3)/(N, 3)/(N, 4) form (identity rotation written out for the unrotated boxes).
    arrays = rail.Scene(obstacles={
        "center": np.array([o["center"] for o in spec["obstacles"]]),
        "half_extents": np.array([o["half_extents"] for o in spec["obstacles"]]),
        "rotation": np.array([o.get("rotation", [1, 0, 0, 0]) for o in spec["obstacles"]]),
    })
    want = [strip_time(v.to_dict()) for v in from_file.verify_batch(plans)]
    for s in (from_dict, direct, robot_obj, arrays):
        assert [strip_time(v.to_dict()) for v in s.verify_batch(plans)] == want
    assert direct.to_dict()["obstacles"] == spec["obstacles"]
    assert direct.obstacles == spec["obstacles"]


def test_random_batch_matches_the_cli(rail_verify, random_batch):
    scene_path, plan_path = random_batch
    cli = strip_time(rail_verify(scene_path, plan_path))
    scene = rail.Scene.from_json(scene_path)
    plans = json.loads(plan_path.read_text())
    assert len(plans) == 300
    got = [strip_time(v.to_dict()) for v in scene.verify_batch(plans)]
    assert got == cli
    # The batch is a mix, so the comparison covers every kind of answer.
    assert 30 <= sum(v["safe"] for v in got) <= 270
    assert any(v["conflicts"] for v in got) and any(v["violations"] for v in got)
    # Single calls give the same verdicts as the batch.
    for p, want in list(zip(plans, cli))[::10]:
        assert strip_time(scene.verify(p["q"], p["qd"], p["dt"]).to_dict()) == want


@pytest.mark.parametrize("opts", [("--partitions", "2", "--refine", "0"), ("--partitions", "1", "--refine", "5", "--arc", "rectangle")])
def test_options_match_the_cli(rail_verify, random_batch, tmp_path, opts):
    scene_path, plan_path = random_batch
    plans = json.loads(plan_path.read_text())[:60]
    sub = tmp_path / "plans.json"
    sub.write_text(json.dumps(plans))
    cli = strip_time(rail_verify(scene_path, sub, *opts))
    kw = {"partitions": int(opts[1]), "refine": int(opts[3])}
    if "--arc" in opts:
        kw["arc"] = opts[5]
    got = [strip_time(v.to_dict()) for v in rail.Scene.from_json(scene_path).verify_batch(plans, **kw)]
    assert got == cli


URDF = """<robot name="two">
  <link name="base"><collision><geometry><box size="0.2 0.2 0.1"/></geometry></collision></link>
  <link name="upper"><collision><origin xyz="0 0 0.25"/><geometry><cylinder radius="0.05" length="0.5"/></geometry></collision></link>
  <link name="tool"><collision><geometry><sphere radius="0.03"/></geometry></collision></link>
  <joint name="j1" type="revolute"><parent link="base"/><child link="upper"/><origin xyz="0 0 0.1"/><axis xyz="0 1 0"/><limit lower="-1" upper="1" velocity="2"/></joint>
  <joint name="j2" type="fixed"><parent link="upper"/><child link="tool"/><origin xyz="0 0 0.5"/></joint>
</robot>"""


def test_urdf_robot_matches_the_cli(rail_verify, tmp_path):
    (tmp_path / "two.urdf").write_text(URDF)
    obstacles = [{"center": [0.45, 0.0, 0.3], "half_extents": [0.05, 0.2, 0.05]}]
    (tmp_path / "scene.json").write_text(json.dumps({"robot": {"urdf": "two.urdf"}, "obstacles": obstacles}))
    # Swing j1 from 0 towards +1 rad (the tool towards the box at x = 0.45) and a small move.
    plans = []
    for amp in (0.1, 1.0):
        t = np.linspace(0, 1, 11)
        q = (amp * (3 * t**2 - 2 * t**3))[:, None]
        qd = (amp * (6 * t - 6 * t**2))[:, None]
        plans.append({"dt": 0.1, "q": q.tolist(), "qd": qd.tolist(), "accel_bound": [12.0]})
    (tmp_path / "plans.json").write_text(json.dumps(plans))
    cli = strip_time(rail_verify(tmp_path / "scene.json", tmp_path / "plans.json"))
    robot = rail.Robot.from_urdf(tmp_path / "two.urdf")
    assert robot.n_joints == 1 and robot.qdd_max is None and robot.link_names == ["base", "upper", "tool"]
    for scene in (rail.Scene.from_json(tmp_path / "scene.json"), rail.Scene(robot, obstacles=obstacles)):
        got = [strip_time(v.to_dict()) for v in scene.verify_batch(plans)]
        assert got == cli
    assert cli[0]["safe"] and not cli[1]["collision_free"]


def test_robot_limits():
    r = rail.Robot.panda()
    assert r.n_joints == 7 and r.name == "panda"
    assert r.q_min.dtype == np.float64 and r.q_min.shape == (7,)
    assert np.all(r.q_min < r.q_max) and np.all(r.qd_max > 0) and np.all(r.qdd_max > 0)
    assert "hand" in r.link_names and "fingers" in r.link_names


def test_verify_accepts_array_likes_and_knot_count_edge():
    s = rail.Scene()
    q = [PANDA_HOME, PANDA_HOME]
    v = s.verify(q, np.zeros((2, 7), dtype=np.float32), 0.05)
    assert v.safe and v.collision_free and v.limits_ok and v.conflicts == [] and v.violations == []
    # Integer arrays are converted to float64.
    v2 = s.verify(np.array([[0, -1, 0, -2, 0, 2, 1]] * 3), np.zeros((3, 7), dtype=int), 0.05)
    assert v2.safe
    assert s.verify_batch([]) == []
