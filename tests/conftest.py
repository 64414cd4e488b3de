"""Shared fixtures: small real episodes (real pyrender rendering, real SGBM)."""

from __future__ import annotations

import importlib.util
import shutil
import subprocess
import sys
from pathlib import Path

import gymnasium as gym
import pytest

import stereoloc_gym  # noqa: F401  (registers the ids, sets EGL)

#: Keeps default tests short: a few frames of each scenario.
SHORT = {"episode_frames": 12}


@pytest.fixture
def make_env():
    """Factory of envs that are closed after the test."""
    envs = []

    def _make(env_id: str = "stereoloc_gym:StereoLoc-v0", **kwargs):
        env = gym.make(env_id, **kwargs)
        envs.append(env)
        return env

    yield _make
    for env in envs:
        env.close()


#: A tiny third-party package registering optimizers through our entry-point group.
PLUGIN_PKG = Path(__file__).parent / "optimizers" / "plugin_pkg"


@pytest.fixture
def installed_plugin(tmp_path, monkeypatch):
    """``tests/optimizers/plugin_pkg`` pip-installed into a scratch ``--target`` on
    ``sys.path``, with the optimizer registry rescanned; undone afterwards."""
    import setuptools

    from stereoloc_gym.optimizers.registry import refresh_plugins

    major, minor = (int(p) for p in setuptools.__version__.split(".")[:2])
    if (major, minor) < (70, 1) and importlib.util.find_spec("wheel") is None:
        pytest.skip("building the plugin needs the 'wheel' package (or setuptools >= 70.1)")
    src = tmp_path / "src"
    shutil.copytree(PLUGIN_PKG, src)  # build outside the repo
    target = tmp_path / "site"
    cmd = [sys.executable, "-m", "pip", "install", "--no-deps", "--no-build-isolation",
           "--no-index", "-q", "--target", str(target), str(src)]  # fmt: skip
    proc = subprocess.run(cmd, capture_output=True, text=True, timeout=120)
    if proc.returncode != 0:
        pytest.fail(f"pip install of the plugin failed:\n{proc.stdout}\n{proc.stderr}")
    monkeypatch.syspath_prepend(str(target))
    refresh_plugins()
    yield target
    monkeypatch.undo()
    refresh_plugins()
    sys.modules.pop("my_tracker", None)
