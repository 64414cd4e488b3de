"""Where scenario and suite files are, and the files a scenario names (one resolver each)."""

from __future__ import annotations

import importlib.resources
import tomllib
from pathlib import Path
from typing import Any

from stereoloc_gym.config.schema import Scenario, ScenarioError


def shipped_names(subdir: str = "") -> list[str]:
    """Names of the TOML files shipped in ``stereoloc_gym.scenarios[/subdir]``."""
    root = importlib.resources.files("stereoloc_gym.scenarios")
    if subdir:
        root = root / subdir
    if not root.is_dir():
        return []
    return sorted(p.name[:-5] for p in root.iterdir() if p.name.endswith(".toml"))


def resolve_shipped_toml(
    name_or_path: str | Path,
    *,
    subdir: str = "",
    kind: str = "scenario",
    error: type[Exception] = ValueError,
) -> Path:
    """A shipped name (``"urban_grid"``) or a path, as an existing TOML file path.

    Raises:
        error: naming the missing file, or the unknown name and the shipped ones.
    """
    p = Path(name_or_path)
    if p.suffix == ".toml" or p.exists():
        if not p.is_file():
            raise error(f"{kind} file {str(p)!r} does not exist")
        return p
    root = importlib.resources.files("stereoloc_gym.scenarios")
    res = (root / subdir if subdir else root) / f"{name_or_path}.toml"
    if not res.is_file():
        raise error(
            f"unknown {kind} {str(name_or_path)!r}; shipped: "
            f"{', '.join(shipped_names(subdir))} (or pass a path to a .toml file)"
        )
    return Path(str(res))


def read_toml(path: Path, error: type[Exception] = ValueError) -> dict[str, Any]:
    """Parse a TOML file; a syntax error raises ``error`` naming the file."""
    try:
        with open(path, "rb") as fh:
            return tomllib.load(fh)
    except tomllib.TOMLDecodeError as exc:
        raise error(f"{path}: not valid TOML: {exc}") from None


def scenario_names() -> list[str]:
    """Names of the scenarios shipped with the package."""
    return shipped_names()


def resolve_scenario_path(name_or_path: str | Path) -> Path:
    """Turn a shipped scenario name or a path into an existing file path."""
    return resolve_shipped_toml(name_or_path, kind="scenario", error=ScenarioError)


def resolve_relative(anchor: Scenario | str | Path, file: str | Path) -> Path:
    """A path named in a file, resolved against the directory of the naming file.

    The one resolver of relative paths: every file a scenario names
    (``world.mesh_file``, ``world.cityjson_file``, ``map.file``, ``log.path``,
    ``log.poses_file``, ``rig.calibration_file``) is relative to the scenario file, and
    a suite's scenario paths are relative to the suite file.

    Args:
        anchor: the naming file: a :class:`Scenario` (its ``source_file``) or a path.
            Empty (a scenario built in code): relative paths stay relative to the
            working directory.
        file: the path as written; an absolute one is returned unchanged.

    Returns:
        The path (not checked for existence).
    """
    base = anchor.source_file if isinstance(anchor, Scenario) else str(anchor)
    p = Path(file)
    if not p.is_absolute() and base:
        p = Path(base).parent / p
    return p


def resolve_world_path(s: Scenario) -> Path | None:
    """The file the world is read from (``mesh`` or ``cityjson`` kinds), else ``None``."""
    if s.world.kind == "mesh":
        return resolve_relative(s, s.world.mesh_file)
    if s.world.kind == "cityjson":
        return resolve_relative(s, s.world.cityjson_file)
    return None


def resolve_log_path(s: Scenario) -> Path:
    """Path of ``log.path`` (see :func:`resolve_relative`)."""
    return resolve_relative(s, s.log.path)


def resolve_log_poses_file(s: Scenario) -> Path | None:
    """Path of ``log.poses_file`` (see :func:`resolve_relative`), ``None`` if unset."""
    return resolve_relative(s, s.log.poses_file) if s.log.poses_file else None
