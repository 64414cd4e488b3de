"""The mapping drive: a second pass through an episode's streets, recorded before it.

Trackers that build their own map (City GPS) get, before the episode, a drive along the
same streets: the episode's route shifted sideways by a constant drawn offset (another
line in the lane), with its own clutter, its own GNSS-INS and odometry noise and its own
stereo noise, and GNSS valid on every frame (the map is surveyed with GNSS priors). The
episode's truth is used only to lay the route, as a surveying car would drive the
streets the test car will later drive; the tracker receives the drive's sensor data,
never its truth.
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from stereoloc_gym.config.schema import OutageConfig, Scenario
from stereoloc_gym.errors import InvalidValueError
from stereoloc_gym.sensing.frames import GnssSample
from stereoloc_gym.sensing.pipeline import StereoPipeline
from stereoloc_gym.sources.synthetic import SyntheticSource
from stereoloc_gym.world.types import Trajectory

#: Largest sideways offset of the mapping drive from the episode's route, metres.
MAX_LATERAL_OFFSET_M = 0.75


@dataclass(frozen=True)
class MappingFrame:
    """One frame of the mapping drive: what the car recorded, without the truth.

    Attributes:
        index: frame index in the mapping drive.
        t_s: timestamp, seconds from the drive's start.
        left, right: ``(H, W, 3) uint8`` rectified images.
        depth_m: ``(H, W) float32`` stereo depth (the scenario's matcher), 0 = invalid.
        gnss: the GNSS-INS reading (valid on every frame of a mapping drive).
        speed_mps, yaw_rate_rps: odometry.
    """

    index: int
    t_s: float
    left: NDArray[np.uint8]
    right: NDArray[np.uint8]
    depth_m: NDArray[np.float32]
    gnss: GnssSample
    speed_mps: float
    yaw_rate_rps: float


@dataclass(frozen=True)
class MappingDrive:
    """A second pass through the episode's streets, recorded before the episode.

    Attributes:
        frames: the drive's frames, in order.
        rate_hz: frame rate.
        lateral_offset_m: sideways offset from the episode's route (left positive), m.
        description: how the drive differs from the episode.
    """

    frames: tuple[MappingFrame, ...]
    rate_hz: float
    lateral_offset_m: float
    description: str


def shifted_trajectory(traj: Trajectory, lateral_m: float) -> Trajectory:
    """``traj`` moved ``lateral_m`` to the left of each pose (a copy)."""
    T = traj.world_T_vehicle.copy()
    T[:, :3, 3] += lateral_m * T[:, :3, 1]
    return Trajectory(traj.t_s.copy(), T, traj.speed_mps.copy(), traj.yaw_rate_rps.copy())


def record_mapping_drive(
    scenario: Scenario,
    route: Trajectory,
    rng: np.random.Generator,
    *,
    frames: int | None = None,
) -> MappingDrive:
    """Drive ``route`` again, shifted sideways, and record what the sensors give.

    Args:
        scenario: the episode's scenario (its world, rig, sensors and matcher).
        route: the episode's true trajectory (only its path is used).
        rng: the mapping drive's generator (derive it from the episode seed).
        frames: record only the first ``frames`` frames (default: all).

    Returns:
        The :class:`MappingDrive`.
    """
    if scenario.world.kind == "log":
        raise InvalidValueError(
            f"{scenario.name}: a mapping drive needs a synthetic world, not a log"
        )
    n = len(route) if frames is None else min(int(frames), len(route))
    r_offset, r_drive = (np.random.default_rng(int(s)) for s in rng.integers(0, 2**63 - 1, 2))
    lateral = float(r_offset.uniform(-MAX_LATERAL_OFFSET_M, MAX_LATERAL_OFFSET_M))
    s = dataclasses.replace(scenario, outages=OutageConfig())
    source = SyntheticSource(s)
    try:
        source.reset(r_drive, trajectory=shifted_trajectory(route, lateral))
        pipeline = StereoPipeline(s.stereo, source.rig)
        out = []
        for k in range(n):
            f = source.frame(k)
            st = pipeline.process(f)
            # the noise-model depth mode renders only the left image per frame
            right = f.right if f.right is not None else source.right_image(k)
            out.append(
                MappingFrame(
                    k,
                    f.t_s,
                    f.left,
                    right,
                    st.depth_m.astype(np.float32),
                    f.gnss,
                    f.speed_mps,
                    f.yaw_rate_rps,
                )  # fmt: skip
            )
    finally:
        source.close()
    return MappingDrive(
        tuple(out),
        float(scenario.rate_hz),
        lateral,
        f"the episode's streets again, {lateral:+.2f} m sideways, its own clutter, GNSS-INS "
        "and odometry noise, GNSS on every frame",
    )


__all__ = ["MAX_LATERAL_OFFSET_M", "MappingDrive", "MappingFrame", "record_mapping_drive"]
