"""The installed layout: the optimizers are ``stereoloc_gym.optimizers`` (no top-level
``optimizers`` package, so a user's own ``optimizers.py`` cannot shadow them), and the
wheel holds the package only, with the optimizers and the scenario files inside it."""

from __future__ import annotations

import json
import os
import shutil
import subprocess
import sys
import zipfile
from pathlib import Path

import pytest

REPO = Path(__file__).resolve().parents[1]

_USERS_OPTIMIZERS = 'raise ImportError("user\'s own optimizers.py")\n'

_EPISODE = """
import json, sys
import gymnasium as gym
import numpy as np

env = gym.make(
    "stereoloc_gym:StereoLocTrack-v0", scenario="urban_grid", optimizer="my_tracker",
    episode_frames=7, stereo__mode="noise_model", tracker__budget=10,
    outages={"intervals_s": [[0.5, 100.0]]},
)
env.reset(seed=0)
steps = []
for _ in range(7):
    _, _, terminated, truncated, info = env.step(np.array([0.5, 1.0]))
    steps.append([info["mode"], info["evaluations"], info["errors"]["translation_m"]])
    if terminated or truncated:
        break
env.close()
loaded = "optimizers" in sys.modules
try:
    import optimizers  # noqa: F401  (the user's module, first on sys.path)
    shadow = "imported"
except ImportError as exc:
    shadow = str(exc)
print(json.dumps({"steps": steps, "top_level_loaded": loaded, "shadow": shadow}))
"""


@pytest.mark.slow
def test_plugin_runs_beside_a_users_optimizers_py(installed_plugin: Path, tmp_path: Path) -> None:
    """The plugin of tests/optimizers/plugin_pkg drives StereoLocTrack-v0 from a folder
    whose own ``optimizers.py`` would break any ``import optimizers``."""
    work = tmp_path / "work"
    work.mkdir()
    (work / "optimizers.py").write_text(_USERS_OPTIMIZERS, encoding="utf-8")
    env = dict(os.environ, PYTHONPATH=str(installed_plugin))
    proc = subprocess.run(
        [sys.executable, "-c", _EPISODE],
        cwd=work,
        env=env,
        capture_output=True,
        text=True,
        timeout=300,
    )
    assert proc.returncode == 0, proc.stderr[-3000:]
    out = json.loads(proc.stdout.strip().splitlines()[-1])
    # the folder's optimizers.py was first on sys.path, and nothing imported it
    assert out["shadow"] == "user's own optimizers.py"
    assert out["top_level_loaded"] is False
    modes = [s[0] for s in out["steps"]]
    assert modes == ["bootstrap"] * 5 + ["track"] * 2
    assert all(s[1] == 10 for s in out["steps"][5:])  # the plugin searched, at the budget
    assert all(isinstance(s[2], float) and s[2] == s[2] for s in out["steps"])  # finite


#: What the build reads: the metadata, its readme, the licences and the three source folders.
_BUILD_INPUTS = (
    "pyproject.toml",
    "README.md",
    "LICENSE",
    "LICENSES",
    "MANIFEST.in",
    "stereoloc_gym",
    "optimizers",
    "scenarios",
)


@pytest.mark.slow
def test_wheel_holds_the_package_only(tmp_path: Path) -> None:
    """``pip wheel . --no-deps``: every file is under stereoloc_gym/ or the dist-info; the
    optimizers are stereoloc_gym/optimizers/*.py, the scenario files
    stereoloc_gym/scenarios/."""
    src = tmp_path / "src"  # a copy: the build writes build/ and *.egg-info beside it
    src.mkdir()
    skip = shutil.ignore_patterns("__pycache__", "*.pyc")
    for name in _BUILD_INPUTS:
        if (REPO / name).is_dir():
            shutil.copytree(REPO / name, src / name, ignore=skip)
        else:
            shutil.copy(REPO / name, src / name)
    out = tmp_path / "wheels"
    cmd = [sys.executable, "-m", "pip", "wheel", str(src), "--no-deps", "-q", "-w", str(out)]
    proc = subprocess.run(cmd, capture_output=True, text=True, timeout=600)
    assert proc.returncode == 0, proc.stdout + proc.stderr
    (wheel,) = out.glob("stereoloc_gym-*.whl")
    with zipfile.ZipFile(wheel) as zf:
        names = zf.namelist()
    version = wheel.name.split("-")[1]
    assert {n.split("/")[0] for n in names} == {
        "stereoloc_gym",
        f"stereoloc_gym-{version}.dist-info",
    }, sorted({n.split("/")[0] for n in names})
    optimizers = {n for n in names if n.startswith("stereoloc_gym/optimizers/")}
    assert optimizers == {
        f"stereoloc_gym/optimizers/{p.name}" for p in (REPO / "optimizers").glob("*.py")
    }
    scenarios = {n for n in names if n.startswith("stereoloc_gym/scenarios/")}
    tomls = {
        f"stereoloc_gym/scenarios/{p.relative_to(REPO / 'scenarios').as_posix()}"
        for p in (REPO / "scenarios").rglob("*.toml")
    }
    assert "stereoloc_gym/scenarios/urban_grid.toml" in tomls
    assert tomls <= scenarios, sorted(tomls - scenarios)
    assert "stereoloc_gym/errors.py" in names
    # the metadata names every licence of what the wheel holds, with their files
    with zipfile.ZipFile(wheel) as zf:
        meta = zf.read(f"stereoloc_gym-{version}.dist-info/METADATA").decode("utf-8")
    assert "License-Expression: MIT AND CC-BY-4.0 AND CC-BY-NC-SA-3.0" in meta.splitlines()
    for name in ("LICENSE", "LICENSES/CC-BY-4.0.txt", "LICENSES/CC-BY-NC-SA-3.0.txt"):
        assert f"License-File: {name}" in meta.splitlines()
        assert f"stereoloc_gym-{version}.dist-info/licenses/{name}" in names
