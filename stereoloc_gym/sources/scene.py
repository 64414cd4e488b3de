"""The static world and the prior map of a scenario (cached), with its files resolved."""

from __future__ import annotations

import functools
from pathlib import Path

import numpy as np

from stereoloc_gym.config.paths import resolve_relative, resolve_world_path
from stereoloc_gym.config.schema import MapConfig, Scenario, WorldConfig
from stereoloc_gym.maps.model import MapModel
from stereoloc_gym.world.types import World


@functools.lru_cache(maxsize=8)
def build_world(cfg: WorldConfig, mesh_path: str = "") -> World:
    """The static world of a scenario (cached: it depends on the scenario only).

    Args:
        cfg: the scenario's ``[world]``.
        mesh_path: the resolved world file for the ``mesh`` and ``cityjson`` kinds.
    """
    if cfg.kind == "procedural":
        from stereoloc_gym.world.city import generate_city

        return generate_city(cfg.city, cfg.seed)
    if cfg.kind == "cityjson":
        from stereoloc_gym.world.city_model import city_world
        from stereoloc_gym.world.cityjson import load_cityjson

        model = load_cityjson(Path(mesh_path), lod=cfg.cityjson_lod or None)
        return city_world(model, cfg.seed)

    from stereoloc_gym.world.mesh_io import load_mesh_world

    return load_mesh_world(Path(mesh_path))


@functools.lru_cache(maxsize=8)
def build_map(
    world_cfg: WorldConfig, map_cfg: MapConfig, mesh_path: str = "", map_path: str = ""
) -> MapModel:
    """The prior map handed to trackers (cached per scenario).

    Args:
        world_cfg, map_cfg: the scenario's ``[world]`` and ``[map]``.
        mesh_path: the resolved world file (see :func:`build_world`).
        map_path: the resolved point-cloud file for ``map.kind = "file"``.
    """
    if map_cfg.kind == "file":
        from stereoloc_gym.maps.pointcloud_io import read_point_cloud

        pts = read_point_cloud(Path(map_path), offset_m=map_cfg.offset_m)
        return MapModel(kind="points", points_m=pts)
    world = build_world(world_cfg, mesh_path)
    if map_cfg.kind == "mesh":
        return MapModel(kind="mesh", parts=world.parts)
    from stereoloc_gym.sources.survey import survey_point_map

    rng = np.random.default_rng([world_cfg.seed, 0x6D6170])
    return MapModel(kind="points", points_m=survey_point_map(world, map_cfg, rng))


def scenario_world_and_map(scenario: Scenario) -> tuple[World, MapModel]:
    """The static world and the prior map of a scenario whose world is not a log
    (both cached), with every file the scenario names resolved against it."""
    world_file = resolve_world_path(scenario)
    mesh = str(world_file) if world_file is not None else ""
    map_file = str(resolve_relative(scenario, scenario.map.file)) if scenario.map.file else ""
    world = build_world(scenario.world, mesh)
    return world, build_map(scenario.world, scenario.map, mesh, map_file)
