"""Objects shared by threads: same verdicts as one thread, the GIL released while Rust works,
an ArmFilter's calls serialised; pickling of scenes and robots."""

import json
import pickle
import threading
import time
from concurrent.futures import ThreadPoolExecutor

import numpy as np

import rail
from conftest import EXAMPLES, PANDA_HOME, strip_time


def test_threads_share_a_scene(random_batch):
    scene_path, plan_path = random_batch
    scene = rail.Scene.from_json(scene_path)
    plans = json.loads(plan_path.read_text())[:120]
    serial = [strip_time(v.to_dict()) for v in scene.verify_batch(plans)]
    with ThreadPoolExecutor(8) as ex:
        threaded = list(ex.map(lambda p: strip_time(scene.verify(p["q"], p["qd"], p["dt"]).to_dict()), plans))
        batches = list(ex.map(lambda k: [strip_time(v.to_dict()) for v in scene.verify_batch(plans[k::4])], range(4)))
    assert threaded == serial
    for k in range(4):
        assert batches[k] == serial[k::4]


def test_the_gil_is_released_while_verifying(random_batch):
    scene_path, plan_path = random_batch
    scene = rail.Scene.from_json(scene_path)
    plans = json.loads(plan_path.read_text()) * 4  # 1200 plans
    count = [0]
    stop = threading.Event()

    def spin():
        while not stop.is_set():
            count[0] += 1

    t = threading.Thread(target=spin)
    t.start()
    try:
        time.sleep(0.05)
        c0, t0 = count[0], time.perf_counter()
        time.sleep(0.2)  # sleep releases the GIL: the spinner's free rate
        rate = (count[0] - c0) / (time.perf_counter() - t0)
        c0, t0 = count[0], time.perf_counter()
        scene.verify_batch(plans, refine=4)
        during = count[0] - c0
        elapsed = time.perf_counter() - t0
    finally:
        stop.set()
        t.join()
    # Holding the GIL, the spinner would get at most one switch interval (5 ms) of the call.
    held_bound = rate * 0.005
    assert elapsed > 0.1, "the batch is too short to tell"
    print(f"spinner: {during} increments during {elapsed:.3f} s; free rate {rate:.0f}/s; bound if held {held_bound:.0f}")
    assert during > 4 * held_bound, (during, rate, elapsed)


def test_threads_share_an_arm_filter():
    scene = rail.Scene.from_json(EXAMPLES / "panda_scene.json")
    f = rail.ArmFilter(scene, 0.05, 4)
    q = np.array(PANDA_HOME)
    f.reset(q, np.zeros(7))
    plan = np.tile(q, (8, 1))  # stay: certified, a backup exists
    with ThreadPoolExecutor(6) as ex:
        infos = list(ex.map(lambda _: f.filter(q, np.zeros(7), plan)[1], range(24)))
    # Serialised: every re-plan recorded once, none lost or doubled.
    assert sorted(i["replan"] for i in infos) == list(range(24))
    assert not any(i["intervened"] for i in infos)
    assert f.interventions == 0


def test_pickle_scene_and_robot(tmp_path):
    from test_verify import URDF

    scene = rail.Scene.from_json(EXAMPLES / "panda_scene.json")
    plans = json.loads((EXAMPLES / "panda_plans_batch.json").read_text())
    again = pickle.loads(pickle.dumps(scene))
    assert again.to_dict() == scene.to_dict()
    assert [strip_time(v.to_dict()) for v in again.verify_batch(plans)] == [strip_time(v.to_dict()) for v in scene.verify_batch(plans)]
    (tmp_path / "two.urdf").write_text(URDF)
    r = pickle.loads(pickle.dumps(rail.Robot.from_urdf(tmp_path / "two.urdf")))
    assert r.n_joints == 1 and r.name == "two"
    s = pickle.loads(pickle.dumps(rail.Scene(r, obstacles=[{"center": [1, 0, 0], "half_extents": [0.1] * 3}])))
    assert s.n_joints == 1 and s.to_dict()["robot"] == {"urdf": str(tmp_path / "two.urdf")}
