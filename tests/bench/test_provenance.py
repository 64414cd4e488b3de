"""Provenance in every results row: commit, host, GL renderer, backend, threading, versions."""

from __future__ import annotations

import os
import platform
import subprocess
import sys
from datetime import datetime, timedelta
from importlib import metadata
from pathlib import Path

from stereoloc_gym.bench.provenance import REPLAYED, dependency_versions
from stereoloc_gym.bench.results import read_results
from stereoloc_gym.bench.runner import run_suite

REPO = Path(__file__).resolve().parents[2]

SUITE = """name = "prov"
seeds = [0]
optimizers = ["pso", "mpml"]

[overrides]
episode_frames = 6
divergence_m = 1000.0
stereo.mode = "noise_model"
cost.backend = "fast"
outages.intervals_s = [[0.15, 100.0]]
tracker.bootstrap_frames = 2
tracker.budget = 10
world.city.blocks_x = 2
world.city.blocks_y = 2
clutter.moving_cars = 0
clutter.pedestrians = 0

[[groups]]
name = "g"
scenario = "urban_grid"
"""

REQUIRED = ("embreex", "numba", "scipy", "filterpy", "trimesh", "gymnasium", "PyOpenGL",
            "pyrender2", "opencv-python-headless", "numpy")  # fmt: skip


def _git(*args: str) -> str:
    return subprocess.run(["git", "-C", str(REPO), *args], capture_output=True, text=True,
                          check=True).stdout.strip()  # fmt: skip


def test_rows_carry_provenance(tmp_path):
    suite = tmp_path / "prov.toml"
    suite.write_text(SUITE)
    out = tmp_path / "out"
    run_suite(suite, out, progress=False)  # the first cell renders the episode, the second replays
    rows = {r["optimizer"]: r for r in read_results(out)}
    assert {r["status"] for r in rows.values()} == {"ok"}
    head = _git("rev-parse", "HEAD")
    dirty = bool(_git("status", "--porcelain", "--untracked-files=no"))
    for r in rows.values():
        p = r["provenance"]
        assert p["commit"] == head and p["dirty"] is dirty
        when = datetime.fromisoformat(p["date"])
        assert when.utcoffset() == timedelta(0)
        assert p["cpu_model"] and p["cpu_model"] != "unknown"
        assert p["cpu_count"] == os.cpu_count()
        assert p["cost_backend"] == "fast"
        # the fast backend's parallel numba functions ran in this process
        assert p["numba_threading_layer_source"] == "ran"
        assert p["numba_threading_layer"] in ("tbb", "omp", "workqueue")
        assert p["python"] == platform.python_version()
        for name in REQUIRED:
            assert p["dependencies"][name] == metadata.version(name), name
        # the old readers' versions are unchanged
        assert set(r["versions"]) == {"stereoloc_gym", "numpy", "opencv", "pyrender", "python"}
    rendered = rows["pso"]["provenance"]["gl_renderer"]
    assert rendered and rendered not in (REPLAYED, "none", "unknown")
    assert rows["mpml"]["provenance"]["gl_renderer"] == REPLAYED


def test_dependency_versions_cover_the_requirements():
    deps = dependency_versions()
    reqs = [r for r in metadata.requires("stereoloc-gym") or [] if "extra ==" not in r]
    assert len(deps) == len(reqs) + 1  # and the package itself
    assert deps["stereoloc-gym"] == metadata.version("stereoloc-gym")
    for name in REQUIRED:
        assert deps[name] == metadata.version(name)


def test_no_git_is_no_error():
    """Without a git executable the commit is None, never an error."""
    code = "from stereoloc_gym.bench.provenance import git_state; print(git_state())"
    bin_dir = Path(sys.executable).parent  # the interpreter's, without git
    assert not (bin_dir / "git").exists()
    env = {**os.environ, "PATH": str(bin_dir)}
    res = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True,
                         env=env, cwd=REPO, timeout=120, check=True)  # fmt: skip
    assert res.stdout.strip() == "(None, None)"
