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


def resolve_calibration_path(s: Scenario) -> Path:
    """Absolute path of ``rig.calibration_file`` (relative to the scenario file)."""
    path = Path(s.rig.calibration_file)
    if not path.is_absolute() and s.source_file:
        path = Path(s.source_file).parent / path
    return path


def resolve_mesh_path(s: Scenario) -> Path:
    """Absolute path of ``world.mesh_file`` (relative to the scenario file)."""
    mesh = Path(s.world.mesh_file)
    if not mesh.is_absolute() and s.source_file:
        mesh = Path(s.source_file).parent / mesh
    return mesh


def resolve_relative(s: Scenario, file: str) -> Path:
    """A path named in a scenario, made absolute relative to the scenario file."""
    p = Path(file)
    if not p.is_absolute() and s.source_file:
        p = Path(s.source_file).parent / p
    return p


def resolve_world_path(s: Scenario) -> Path | None:
    """The file the world is read from (``mesh`` or ``cityjson`` kinds), else ``None``."""
    if s.world.kind == "mesh":
        return resolve_mesh_path(s)
    if s.world.kind == "cityjson":
        return resolve_relative(s, s.world.cityjson_file)
    return None


def resolve_log_path(s: Scenario) -> Path:
    """Path of ``log.path`` (relative to the scenario file)."""
    return resolve_relative(s, s.log.path)


def resolve_log_poses_file(s: Scenario) -> Path | None:
    """Path of ``log.poses_file`` (relative to the scenario file), ``None`` if unset."""
    return resolve_relative(s, s.log.poses_file) if s.log.poses_file else None

