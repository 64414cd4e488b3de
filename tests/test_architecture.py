"""The layers of the package as a contract: the import-linter contracts of pyproject.toml
hold, break on an upward import or a cycle, and the layers below render load no OpenGL.

The contracts are checked on a copy of the package laid out as it is installed
(``optimizers/`` and ``scenarios/`` inside ``stereoloc_gym/``): the editable install
maps those two folders from the repository's top level, where the import graph
builder does not look for them.
"""

from __future__ import annotations

import ast
import json
import os
import shutil
import subprocess
import sys
from pathlib import Path

import pytest

REPO = Path(__file__).resolve().parents[1]
PYPROJECT = REPO / "pyproject.toml"
CONTRACTS = (
    "stage packages import only downward",
    "optimizers import nothing of the package but errors",
    "no import cycles between packages, nor between the modules of a package",
)
_LINT = (
    "import sys; from importlinter.cli import lint_imports_command; "
    "sys.exit(lint_imports_command())"
)


def installed_layout(dest: Path) -> Path:
    """Copy the package into ``dest`` as it is installed, with the repository's
    pyproject.toml (the contracts) beside it; returns ``dest``."""
    skip = shutil.ignore_patterns("__pycache__", "*.pyc")
    pkg = dest / "stereoloc_gym"
    shutil.copytree(REPO / "stereoloc_gym", pkg, ignore=skip)
    shutil.copytree(REPO / "optimizers", pkg / "optimizers", ignore=skip)
    shutil.copytree(REPO / "scenarios", pkg / "scenarios", ignore=skip)
    shutil.copy(PYPROJECT, dest / "pyproject.toml")
    return dest


def lint_imports(tree: Path) -> subprocess.CompletedProcess[str]:
    """``lint-imports`` in ``tree`` (its pyproject.toml's contracts, its package)."""
    env = dict(os.environ, PYTHONPATH=str(tree))
    return subprocess.run(
        [sys.executable, "-c", _LINT, "--no-cache"],
        cwd=tree,
        env=env,
        capture_output=True,
        text=True,
        timeout=120,
    )


@pytest.fixture
def tree(tmp_path: Path) -> Path:
    return installed_layout(tmp_path / "tree")


def test_contracts_hold(tree: Path) -> None:
    proc = lint_imports(tree)
    out = proc.stdout + proc.stderr
    assert proc.returncode == 0, out
    for name in CONTRACTS:
        assert f"{name} KEPT" in out, out
    assert "Contracts: 3 kept, 0 broken." in out, out


def _append(path: Path, text: str) -> None:
    path.write_text(path.read_text(encoding="utf-8") + text, encoding="utf-8")


_TYPE_CHECKING_ENV = """
from typing import TYPE_CHECKING

if TYPE_CHECKING:
    from stereoloc_gym.envs.stereoloc import StereoLocEnv  # noqa
"""
_LAZY_RENDER = """

def _virtual_view():
    from stereoloc_gym.render import renderer  # noqa
"""

BREAKS = {
    "upward import": (
        "core/geometry.py",
        "from stereoloc_gym.envs import stereoloc  # noqa\n",
        [
            "stereoloc_gym.core is not allowed to import stereoloc_gym.envs",
            "stereoloc_gym.core.geometry -> stereoloc_gym.envs.stereoloc",
            "No cycles are allowed in stereoloc_gym.",
        ],
    ),
    "import inside a function, between independent siblings": (
        "sensing/stereo.py",
        _LAZY_RENDER,
        [
            "stereoloc_gym.sensing is not allowed to import stereoloc_gym.render",
            "stereoloc_gym.sensing.stereo -> stereoloc_gym.render.renderer",
        ],
    ),
    "type-checking import making a cycle inside a package": (
        "envs/frame_view.py",
        _TYPE_CHECKING_ENV,
        ["No cycles are allowed in stereoloc_gym.envs."],
    ),
    "optimizers importing the package": (
        "optimizers/base.py",
        "from stereoloc_gym.core import geometry  # noqa\n",
        [
            "stereoloc_gym.optimizers is not allowed to import stereoloc_gym.core",
            "stereoloc_gym.optimizers.base -> stereoloc_gym.core.geometry",
        ],
    ),
    "package code using a deprecated 0.1 alias": (
        "bench/suites.py",
        "from stereoloc_gym import scenario  # noqa\n",
        ["stereoloc_gym.bench is not allowed to import stereoloc_gym.scenario"],
    ),
}


@pytest.mark.parametrize("case", list(BREAKS))
def test_contracts_break(tree: Path, case: str) -> None:
    module, text, expected = BREAKS[case]
    _append(tree / "stereoloc_gym" / module, text)
    proc = lint_imports(tree)
    out = proc.stdout + proc.stderr
    assert proc.returncode != 0, out
    for needle in expected:
        assert needle in out, f"{needle!r} not in:\n{out}"


def test_optimizers_may_import_errors(tree: Path) -> None:
    _append(
        tree / "stereoloc_gym" / "optimizers" / "base.py",
        "from stereoloc_gym.errors import StereoLocError  # noqa\n",
    )
    proc = lint_imports(tree)
    assert proc.returncode == 0, proc.stdout + proc.stderr


_IMPORT_ALL = """
import importlib, json, pkgutil, sys
for name in sys.argv[1:]:
    pkg = importlib.import_module(name)
    for info in pkgutil.walk_packages(getattr(pkg, "__path__", []), name + "."):
        importlib.import_module(info.name)
print(json.dumps(sorted(m for m in sys.modules if m.split(".")[0] in ("OpenGL", "pyrender"))))
"""

#: Packages below render (and beside it) that must load no OpenGL, with every module.
NO_OPENGL = {
    "config and core": ["stereoloc_gym.config", "stereoloc_gym.core"],
    "world and maps": ["stereoloc_gym.world", "stereoloc_gym.maps"],
    "errors and optimizers": ["stereoloc_gym.errors", "stereoloc_gym.optimizers"],
    "sensing": ["stereoloc_gym.sensing"],
}


@pytest.mark.parametrize("group", list(NO_OPENGL))
def test_no_opengl_below_render(group: str) -> None:
    packages = NO_OPENGL[group]
    proc = subprocess.run(
        [sys.executable, "-X", "importtime", "-c", _IMPORT_ALL, *packages],
        cwd=REPO,
        capture_output=True,
        text=True,
        timeout=120,
    )
    assert proc.returncode == 0, proc.stderr[-3000:]
    loaded = json.loads(proc.stdout.strip().splitlines()[-1])
    if loaded:
        # -X importtime lists a module after what it imported: the package's modules
        # listed next after the first OpenGL one are its importers, innermost first
        lines = proc.stderr.splitlines()
        first = next(i for i, ln in enumerate(lines) if "OpenGL" in ln or "pyrender" in ln)
        chain = [ln for ln in lines[first:] if "stereoloc_gym" in ln][:6]
        pytest.fail(f"importing {packages} loads {loaded[:5]}; importers:\n" + "\n".join(chain))


def test_root_import_loads_no_stage_package() -> None:
    """``import stereoloc_gym`` registers the env ids and loads none of the stages."""
    code = "import json, sys, stereoloc_gym; print(json.dumps(sorted(sys.modules)))"
    proc = subprocess.run(
        [sys.executable, "-c", code], cwd=REPO, capture_output=True, text=True, timeout=60
    )
    assert proc.returncode == 0, proc.stderr
    ours = {m for m in json.loads(proc.stdout) if m.split(".")[0] == "stereoloc_gym"}
    bottom = {f"stereoloc_gym.{m}" for m in ("_gl", "_registration", "errors")}
    assert ours - bottom == {"stereoloc_gym"}


#: Imports by a name computed at run time, which the contracts cannot see, with why.
DYNAMIC_IMPORTS = {
    # the deprecated stereoloc_gym.tracking.run_episode (until 0.2): envs is above tracking
    ("stereoloc_gym/tracking/__init__.py", "import_module"),
    # the external optimizer libraries (nevergrad, cma), not the package
    ("optimizers/external.py", "__import__"),
    # the built-in trackers, imported when their name is asked for: modules of the same
    # package (stereoloc_gym.trackers), so no layer is crossed
    ("stereoloc_gym/trackers/registry.py", "import_module"),
}


def _dynamic_imports(path: Path) -> set[str]:
    found = set()
    for node in ast.walk(ast.parse(path.read_text(encoding="utf-8"))):
        if isinstance(node, ast.Call):
            fn = node.func
            name = fn.attr if isinstance(fn, ast.Attribute) else getattr(fn, "id", "")
            if name in ("import_module", "__import__"):
                found.add(name)
    return found


def test_dynamic_imports_are_the_known_ones() -> None:
    found = {
        (str(p.relative_to(REPO)), name)
        for root in ("stereoloc_gym", "optimizers")
        for p in sorted((REPO / root).rglob("*.py"))
        for name in _dynamic_imports(p)
    }
    assert found == DYNAMIC_IMPORTS, (
        "an import by computed name escapes the layers contract; import statically or "
        f"list it here with its reason: {sorted(found ^ DYNAMIC_IMPORTS)}"
    )


_OLD_PATHS = """
import importlib, json, sys, warnings
out = {}
for old, names in json.loads(sys.argv[1]).items():
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        try:
            mod = importlib.import_module(old)
            missing = [n for n in names if not hasattr(mod, n)]
        except ModuleNotFoundError:  # a name of a package: stereoloc_gym.tracking.run_episode
            pkg, name = old.rsplit(".", 1)
            missing = [] if hasattr(importlib.import_module(pkg), name) else [name]
    out[old] = {
        "warnings": [str(w.message) for w in caught if w.category is DeprecationWarning],
        "missing": missing,
    }
print(json.dumps(out))
"""

#: The 0.1 paths kept for 0.1.x: where each moved, and names 0.1 users imported from it.
OLD_PATHS = {
    "stereoloc_gym.env": ("stereoloc_gym.envs.stereoloc", ["StereoLocEnv", "COST_BACKENDS"]),
    "stereoloc_gym.scenario": (
        "stereoloc_gym.config",
        ["Scenario", "ScenarioError", "RigConfig", "load_scenario", "scenario_names", "validate"],
    ),
    "stereoloc_gym.logs": ("stereoloc_gym.recordings", ["Recording", "RecordingError"]),
    "stereoloc_gym.logs.native": (
        "stereoloc_gym.recordings.native",
        ["read_native", "write_native", "NativeLogWriter", "POSE_COLUMNS", "frame_name"],
    ),
    "stereoloc_gym.logs.replay": ("stereoloc_gym.sources.recorded", ["RecordedSource"]),
    "stereoloc_gym.logs.export": ("stereoloc_gym.envs.export", ["export_episode"]),
    "stereoloc_gym.logs.kitti": ("stereoloc_gym.recordings.kitti", ["read_kitti_odometry"]),
    "stereoloc_gym.tracking.run_episode": ("stereoloc_gym.envs.episode.run_episode", []),
}


def test_old_paths_still_work_with_a_deprecation_warning() -> None:
    """The 0.1 paths import (for 0.1.x) with their names and a DeprecationWarning that
    names the new place."""
    cases = {old: names for old, (_, names) in OLD_PATHS.items()}
    proc = subprocess.run(
        [sys.executable, "-c", _OLD_PATHS, json.dumps(cases)],
        cwd=REPO,
        capture_output=True,
        text=True,
        timeout=120,
    )
    assert proc.returncode == 0, proc.stderr[-3000:]
    out = json.loads(proc.stdout.strip().splitlines()[-1])
    for old, (new, _) in OLD_PATHS.items():
        assert out[old]["missing"] == [], (old, out[old])
        assert any(f"{old} moved to {new}" in w for w in out[old]["warnings"]), (old, out[old])
