"""Shared fixtures: the repository's paths, the `rail` binary (built by `cargo test --release
--workspace` or `cargo build --release -p rail-cli`; RAIL_BIN overrides), and a runner that
returns what `rail verify` prints."""

import json
import os
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[2]
EXAMPLES = ROOT / "examples"
RAIL_BIN = Path(os.environ.get("RAIL_BIN", ROOT / "target" / "release" / "rail"))

PANDA_HOME = [0.0, -0.785398163397, 0.0, -2.356194490192, 0.0, 1.570796326795, 0.785398163397]


def strip_time(d):
    """A verdict dict without its timing (the only field that may differ between runs)."""
    if isinstance(d, list):
        return [strip_time(x) for x in d]
    d = dict(d)
    d.pop("elapsed_us")
    return d


@pytest.fixture(scope="session")
def rail_bin():
    if not RAIL_BIN.is_file():
        pytest.fail(f"{RAIL_BIN} not found: build it with `cargo build --release -p rail-cli` (or set RAIL_BIN)")
    return RAIL_BIN


@pytest.fixture(scope="session")
def rail_verify(rail_bin):
    """rail_verify(scene_path, plan_path, *options) -> parsed JSON (exit code 0), or
    rail_verify(..., expect_error=True) -> stderr (exit code 2)."""

    def run(scene, plan, *opts, expect_error=False):
        p = subprocess.run([str(rail_bin), "verify", "--scene", str(scene), "--plan", str(plan), *opts],
                           capture_output=True, text=True)
        if expect_error:
            assert p.returncode == 2, (p.returncode, p.stdout, p.stderr)
            return p.stderr
        assert p.returncode == 0, p.stderr
        return json.loads(p.stdout)

    return run


@pytest.fixture(scope="session")
def random_batch(tmp_path_factory):
    """scripts/bench-batch.py's random scene and 300 plans (seed 7): a mix of safe plans,
    conflicts and limit violations."""
    out = tmp_path_factory.mktemp("batch")
    subprocess.run([sys.executable, str(ROOT / "scripts" / "bench-batch.py"), "--plans", "300", "--seed", "7",
                    "--out", str(out)], check=True)
    return out / "scene.json", out / "plans.json"
