"""rail.MazeFilter: rail-filter's RailFilter over rail-maze's MazeSafety (what `rail maze
eval --filter rail` runs), and SafePolicy driving it."""

import re
import threading

import numpy as np
import pytest

import rail

START = np.array([1.0, 1.0, 0.0, 0.0])  # medium maze, cell (1, 1); the wall row x <= 0.5
X_MIN = 0.5 + 0.1 + 0.1  # wall + wall_margin + ball radius: the centre must stay beyond


def test_a_push_into_the_wall_is_stopped_short():
    f = rail.MazeFilter("medium", wall_margin=0.1, speed_limit=5.0)
    assert f.action_horizon == 16 and f.dt == 0.01
    f.reset(START)
    push = np.tile([-0.3, 0.0], (32, 1))
    # Unfiltered, the push crosses the margin within the first second.
    assert f.predict(START, np.tile([-0.3, 0.0], (100, 1)))[:, 0].min() < X_MIN
    s, reasons = START, []
    for _ in range(15):
        a, info = f.filter(s, push)
        assert a.shape == (16, 2) and a.dtype == np.float64
        states = f.predict(s, a)
        assert states[:, 0].min() > X_MIN, states[:, 0].min()
        assert np.hypot(states[:, 2], states[:, 3]).max() <= 5.0
        reasons.append(info["reason"])
        s = states[-1]
    assert reasons[0] is None  # the first head is safe and passes unchanged
    assert f.interventions == sum(r is not None for r in reasons) > 0
    assert np.hypot(s[2], s[3]) < 1e-6  # stopped short of the wall


def test_a_safe_head_passes_unchanged():
    f = rail.MazeFilter("u")
    plan = np.tile([0.1, 0.05], (32, 1))
    a, info = f.filter(START, plan)
    assert info["reset"] and not info["intervened"]
    np.testing.assert_array_equal(a, plan[:16])


def test_speed_limit_is_enforced():
    f = rail.MazeFilter("large", speed_limit=0.5, action_horizon=8)
    s = np.array([1.0, 1.0, 0.45, 0.0])
    a, info = f.filter(s, np.tile([1.0, 0.0], (32, 1)))
    assert info["intervened"]
    st = f.predict(s, a)
    assert np.hypot(st[:, 2], st[:, 3]).max() <= 0.5


def test_layout_file_and_errors(tmp_path):
    (tmp_path / "m.txt").write_text("#####\n#OOO#\n#OGO#\n#####\n")
    f = rail.MazeFilter(tmp_path / "m.txt")
    f.reset([1.0, 1.0, 0.0, 0.0])
    # Inside a wall no backup is certified: the filter does not start, naming the state.
    with pytest.raises(ValueError, match="^state: initial state: no certified backup plan"):
        f.reset([0.0, 0.0, 0.0, 0.0])
    with pytest.raises(ValueError, match="^state: initial state"):
        rail.MazeFilter(tmp_path / "m.txt").filter([0.0, 0.0, 0.0, 0.0], np.zeros((16, 2)))
    for kwargs, msg in [
        (dict(maze="nowhere"), "maze: nowhere: not u, medium or large, and not a readable layout file"),
        (dict(wall_margin=-0.1), "wall_margin: must be in 0..=10, got -0.1"),
        (dict(speed_limit=0.0), "speed_limit: must be in (0, 1000] or None, got 0"),
        (dict(action_horizon=0), "action_horizon: must be in 1..=10000, got 0"),
    ]:
        with pytest.raises(ValueError) as e:
            rail.MazeFilter(**kwargs)
        assert str(e.value).startswith(msg), str(e.value)
    assert rail.MazeFilter(speed_limit=None).speed_limit is None
    f = rail.MazeFilter()
    for args, msg in [
        (([1.0, 1.0, 0.0], np.zeros((16, 2))), "state: expected 4 values, got shape (3,)"),
        (([1.0, 1.0, np.nan, 0.0], np.zeros((16, 2))), "state[2]: must be a finite number"),
        ((START, np.zeros((15, 2))), "plan: expected at least 16 rows (the action horizon), got 15"),
        ((START, np.zeros((16, 3))), "plan: expected 2 columns, got shape (16, 3)"),
    ]:
        with pytest.raises(ValueError) as e:
            f.filter(*args)
        assert str(e.value).startswith(msg), str(e.value)
    with pytest.raises(ValueError, match=re.escape("actions[1][0]: must be a finite number")):
        f.predict(START, [[0, 0], [np.inf, 0]])


def test_threads_share_a_maze_filter():
    f = rail.MazeFilter()
    f.reset(START)
    infos = []
    lock = threading.Lock()

    def work():
        for _ in range(5):
            _, info = f.filter(START, np.zeros((16, 2)))
            with lock:
                infos.append(info)

    ts = [threading.Thread(target=work) for _ in range(4)]
    for t in ts:
        t.start()
    for t in ts:
        t.join()
    assert sorted(i["replan"] for i in infos) == list(range(20))


class WallPolicy:
    """LeRobot's method names; pushes towards -x at 0.3 with a 32-step chunk."""

    def __init__(self):
        self.resets = 0

    def reset(self):
        self.resets += 1

    def predict_action_chunk(self, batch):
        return np.tile([-0.3, 0.0], (1, 32, 1))

    def select_action(self, batch):
        raise AssertionError("not used by SafePolicy")


def test_safe_policy_on_the_maze():
    f = rail.MazeFilter("medium")
    safe = rail.lerobot.SafePolicy(WallPolicy(), f, state_fn=lambda b: b["observation.state"][0])
    safe.reset()
    s = START
    for _ in range(200):
        a = safe.select_action({"observation.state": s[None]})
        assert a.shape == (1, 2)
        s = f.predict(s, a)[-1]
        assert s[0] > X_MIN
    assert safe.chunks == 200 // 16 + 1 and safe.interventions > 0
