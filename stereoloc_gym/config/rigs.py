"""The rig the tracker's cost uses, from the scenario's rig settings."""

from __future__ import annotations

import dataclasses

from stereoloc_gym.config.paths import resolve_relative
from stereoloc_gym.config.schema import Scenario
from stereoloc_gym.core.rig import StereoRig, aligned_xyzrpy_deg_to_camera, read_calibration_file


def tracker_rig(scenario: Scenario, rig: StereoRig) -> StereoRig:
    """The rig the tracker's cost uses: ``rig`` with the scenario's tracker-side
    ``vehicle_T_camera`` (``rig.tracker_vehicle_T_camera`` or ``rig.calibration_file``),
    else ``rig`` itself (the true transform). The sensors keep ``rig``.

    Raises:
        CalibrationFileError: the calibration file is missing or malformed.
    """
    cfg = scenario.rig
    if cfg.tracker_vehicle_T_camera:
        xyzrpy: tuple[float, ...] = cfg.tracker_vehicle_T_camera
    elif cfg.calibration_file:
        xyzrpy = read_calibration_file(resolve_relative(scenario, cfg.calibration_file))
    else:
        return rig
    return dataclasses.replace(rig, vehicle_T_camera=aligned_xyzrpy_deg_to_camera(xyzrpy))
