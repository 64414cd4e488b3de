"""pyrender and pyrender2 installed together are refused when the renderer is imported:
real dist-info folders in a temporary site folder, real imports in a fresh process."""

from __future__ import annotations

import json
import os
import subprocess
import sys
from importlib import metadata
from pathlib import Path

import pytest

from stereoloc_gym.errors import StereoLocError
from stereoloc_gym.render._pyrender_check import (
    PyrenderConflictError,
    check_pyrender_distributions,
    installed_pyrender_distributions,
)


def _fake_dist(site: Path, name: str, version: str) -> None:
    """A dist-info folder as pip writes it (METADATA and RECORD), with no code."""
    info = site / f"{name}-{version}.dist-info"
    info.mkdir(parents=True)
    (info / "METADATA").write_text(
        f"Metadata-Version: 2.1\nName: {name}\nVersion: {version}\n", encoding="utf-8"
    )
    (info / "RECORD").write_text(f"pyrender/__init__.py,,\n{info.name}/METADATA,,\n")


def test_this_environment_has_pyrender2_alone() -> None:
    found = installed_pyrender_distributions()
    assert set(found) == {"pyrender2"}
    assert found["pyrender2"][0] == metadata.version("pyrender2")
    check_pyrender_distributions()  # does not raise


def test_both_in_one_site_folder_are_refused(tmp_path: Path) -> None:
    _fake_dist(tmp_path, "pyrender", "0.1.45")
    _fake_dist(tmp_path, "pyrender2", "0.2.2")
    assert installed_pyrender_distributions([str(tmp_path)]) == {
        "pyrender": ("0.1.45", str(tmp_path)),
        "pyrender2": ("0.2.2", str(tmp_path)),
    }
    with pytest.raises(PyrenderConflictError) as err:
        check_pyrender_distributions([str(tmp_path)])
    assert isinstance(err.value, StereoLocError) and isinstance(err.value, ImportError)
    msg = str(err.value)
    assert f"pyrender 0.1.45 in {tmp_path}" in msg and f"pyrender2 0.2.2 in {tmp_path}" in msg
    assert "pip uninstall -y pyrender pyrender2 && pip install 'pyrender2>=0.2,<0.3'" in msg


def test_either_alone_passes(tmp_path: Path) -> None:
    for name in ("pyrender", "pyrender2"):
        site = tmp_path / name
        _fake_dist(site, name, "0.1.45" if name == "pyrender" else "0.2.2")
        assert set(installed_pyrender_distributions([str(site)])) == {name}
        check_pyrender_distributions([str(site)])


_IMPORTS = """
import json
out = {}
import stereoloc_gym  # registers the envs: needs no renderer
out["package"] = "ok"
try:
    import stereoloc_gym.render.renderer
    out["render"] = "imported"
except ImportError as exc:
    out["render"] = [type(exc).__name__, str(exc)]
import sys
out["pyrender_loaded"] = "pyrender" in sys.modules
print(json.dumps(out))
"""


def test_renderer_import_refused_beside_an_upstream_pyrender(tmp_path: Path) -> None:
    """An upstream ``pyrender`` dist-info on ``sys.path`` beside the installed
    ``pyrender2``: ``import stereoloc_gym`` works, importing the renderer raises before
    pyrender is imported."""
    _fake_dist(tmp_path, "pyrender", "0.1.45")
    env = dict(os.environ, PYTHONPATH=str(tmp_path))
    proc = subprocess.run(
        [sys.executable, "-c", _IMPORTS], env=env, capture_output=True, text=True, timeout=300
    )
    assert proc.returncode == 0, proc.stderr[-3000:]
    out = json.loads(proc.stdout.strip().splitlines()[-1])
    assert out["package"] == "ok"
    kind, msg = out["render"]
    assert kind == "PyrenderConflictError"
    assert f"pyrender 0.1.45 in {tmp_path}" in msg
    assert f"pyrender2 {metadata.version('pyrender2')} in " in msg
    assert out["pyrender_loaded"] is False
