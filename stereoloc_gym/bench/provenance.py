"""Where and with what a benchmark cell ran: the ``provenance`` of its results row.

:func:`cell_provenance` gathers, in the process that ran the cell:

- ``commit`` / ``dirty``: ``git rev-parse HEAD`` and whether tracked files differ from
  it, when the package is imported from a git checkout (``None`` otherwise, or when
  git is missing);
- ``date``: when the provenance was taken (ISO-8601 UTC);
- ``cpu_model`` (``/proc/cpuinfo`` "model name", else :func:`platform.processor`) and
  ``cpu_count``; ``platform`` (:func:`platform.platform`);
- ``gl_renderer``: the ``GL_RENDERER`` string (read once per process) if the cell
  rendered (its episode, a replay export, the map's virtual depth),
  ``"none (replayed)"`` for a cell that replayed a recorded episode without rendering,
  ``"none"`` for one that rendered nothing;
- ``cost_backend``: the cost backend the cell's problems used (the resolved one);
- ``numba_threading_layer`` and ``numba_threading_layer_source``: the layer numba's
  parallel functions ran on (``"ran"``), or the configured one if none ran
  (``"configured"``);
- ``python`` and ``dependencies``: the version of the package and of every
  distribution in its requirements (``None`` for one not installed).

Process-wide facts (git, CPU, versions) are gathered once per process.
"""

from __future__ import annotations

import functools
import os
import platform
import re
import subprocess
from datetime import UTC, datetime
from pathlib import Path
from typing import Any

#: dependencies whose version shapes the numbers (the leaderboard flags groups whose rows
#: differ in one), with the GL renderer string.
NUMBER_SHAPING = ("embreex", "numba", "scipy", "numpy", "opencv-python-headless")

#: the ``gl_renderer`` of a replayed cell that rendered nothing.
REPLAYED = "none (replayed)"

__all__ = [
    "NUMBER_SHAPING",
    "REPLAYED",
    "cell_provenance",
    "cpu_info",
    "dependency_versions",
    "git_state",
    "gl_renderer_since",
    "gl_renders",
    "numba_threading",
]


@functools.cache
def git_state() -> tuple[str | None, bool | None]:
    """``(commit, dirty)`` of the checkout the package is imported from.

    ``(None, None)`` when the package is not in a git work tree (an installed wheel),
    git is missing or fails; never raises.
    """
    import stereoloc_gym

    pkg = Path(stereoloc_gym.__file__).resolve().parent
    if "site-packages" in pkg.parts or "dist-packages" in pkg.parts:
        return None, None

    def git(*args: str) -> str | None:
        try:
            r = subprocess.run(
                ["git", "-C", str(pkg), *args],
                capture_output=True,
                text=True,
                timeout=20,
                check=False,
            )
        except (OSError, subprocess.SubprocessError):
            return None
        return r.stdout if r.returncode == 0 else None

    commit = git("rev-parse", "HEAD")
    if not commit:
        return None, None
    status = git("status", "--porcelain", "--untracked-files=no")
    return commit.strip(), (bool(status.strip()) if status is not None else None)


@functools.cache
def cpu_info() -> tuple[str, int]:
    """``(CPU model name, logical core count)`` of this host."""
    model = ""
    try:
        text = Path("/proc/cpuinfo").read_text(errors="replace")
        m = re.search(r"^model name\s*:\s*(.+)$", text, re.MULTILINE)
        model = m.group(1).strip() if m else ""
    except OSError:
        pass
    return model or platform.processor() or "unknown", int(os.cpu_count() or 0)


def _requirement_names() -> list[str]:
    from importlib import metadata

    try:
        reqs = metadata.requires("stereoloc-gym") or []
    except metadata.PackageNotFoundError:
        return []
    names = []
    for r in reqs:
        if "extra ==" in r:
            continue
        m = re.match(r"[A-Za-z0-9][A-Za-z0-9._-]*", r.strip())
        if m:
            names.append(m.group(0))
    return sorted(set(names), key=str.lower)


@functools.cache
def dependency_versions() -> dict[str, str | None]:
    """``{distribution: version}`` for the package and each of its requirements
    (``None`` for one not installed)."""
    from importlib import metadata

    import stereoloc_gym

    out: dict[str, str | None] = {"stereoloc-gym": str(stereoloc_gym.__version__)}
    for name in _requirement_names():
        try:
            out[name] = metadata.version(name)
        except metadata.PackageNotFoundError:
            out[name] = None
    return out


def numba_threading() -> tuple[str, str]:
    """``(layer, source)``: numba's threading layer and ``"ran"`` once a parallel
    function ran in this process, else the configured layer and ``"configured"``."""
    import numba

    try:
        return str(numba.threading_layer()), "ran"
    except ValueError:  # no parallel function ran yet
        return str(numba.config.THREADING_LAYER), "configured"


def gl_renders() -> int:
    """How many renders this process did (0 when it never imported the renderer)."""
    import sys

    if "stereoloc_gym.render.renderer" not in sys.modules:
        return 0
    from stereoloc_gym.render.renderer import gl_usage

    return gl_usage()[0]


def gl_renderer_since(renders_before: int, replayed: bool) -> str:
    """The ``gl_renderer`` of a cell that started when :func:`gl_renders` was
    ``renders_before``.

    Args:
        renders_before: the render count at the start of the cell.
        replayed: whether the cell replayed a recorded episode.

    Returns:
        The GL_RENDERER string if the cell rendered, else :data:`REPLAYED` or ``"none"``.
    """
    if gl_renders() > renders_before:
        from stereoloc_gym.render.renderer import gl_usage

        return gl_usage()[1] or "unknown"
    return REPLAYED if replayed else "none"


def cell_provenance(gl_renderer: str, cost_backend: str | None) -> dict[str, Any]:
    """The ``provenance`` of a results row, taken in the process that ran the cell.

    Args:
        gl_renderer: see :func:`gl_renderer_since`.
        cost_backend: the resolved cost backend (``None`` if the cell failed first).

    Returns:
        The dict described in the module docstring (JSON-ready).
    """
    commit, dirty = git_state()
    model, cores = cpu_info()
    layer, source = numba_threading()
    return {
        "commit": commit,
        "dirty": dirty,
        "date": datetime.now(UTC).isoformat(timespec="seconds"),
        "cpu_model": model,
        "cpu_count": cores,
        "platform": platform.platform(),
        "gl_renderer": gl_renderer,
        "cost_backend": cost_backend,
        "numba_threading_layer": layer,
        "numba_threading_layer_source": source,
        "python": platform.python_version(),
        "dependencies": dict(dependency_versions()),
    }
