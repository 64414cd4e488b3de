"""Writing an env episode as a native log, so it can be replayed without rendering.

:func:`export_episode` resets the env with a seed, walks its source through every
frame and writes what the sensors gave (see :mod:`stereoloc_gym.logs.native`):

* the left image (and the right one for SGBM scenarios);
* the stereo data: for ``stereo.mode = "noise_model"`` the source's depth as it
  came (the env's pruning then runs on it as live); for SGBM the depth *and* the
  disparity the env's pipeline computed, so a replay need not run SGBM again and
  sees the matcher's numbers exactly;
* the GNSS-INS readings exactly as the live source gave them (outages applied;
  ``gnss_origin`` says they are simulated), the odometry and the ground truth;
* the world's extent (``bounds_xy``), so the replaying env encodes actions in the
  same pose box as the live one.

A replay (:class:`~stereoloc_gym.sources.recorded.RecordedSource` with the same
scenario) then reproduces the live observations bit for bit (with ``depth="npy"``;
``"png"`` stores millimetres).
"""

from __future__ import annotations

from pathlib import Path

import gymnasium as gym
import numpy as np

from stereoloc_gym.errors import InvalidTypeError, InvalidValueError
from stereoloc_gym.recordings.native import NativeLogWriter

__all__ = ["export_episode"]


def export_episode(
    env: gym.Env,
    seed: int,
    out_dir: str | Path,
    *,
    depth: str = "npy",
    overwrite: bool = False,
) -> Path:
    """Run one episode of ``env``'s source and write it as a native log.

    The env is reset with ``seed`` (the same draws as a live episode with that seed)
    and every frame of the episode is written; the env is left after the reset of
    that episode (no step is taken).

    Args:
        env: a ``StereoLoc-v0`` env (wrapped or not).
        seed: the episode seed.
        out_dir: the log directory to create (written atomically).
        depth: ``"npy"`` (float32 metres, exact) or ``"png"`` (uint16 millimetres).
        overwrite: replace an existing ``out_dir``.

    Returns:
        ``out_dir``.

    Raises:
        TypeError: ``env`` is not a ``StereoLoc-v0`` env.
        FileExistsError: ``out_dir`` exists and ``overwrite`` is False.
    """
    from stereoloc_gym.envs.stereoloc import StereoLocEnv

    u = env.unwrapped
    if not isinstance(u, StereoLocEnv):
        raise InvalidTypeError(f"export_episode needs a StereoLoc-v0 env, got {type(u).__name__}")
    s = u.scenario
    env.reset(seed=seed)
    src = u.source
    sgbm_pipeline = s.stereo.mode == "sgbm"
    notes = [
        f"episode of scenario {s.name!r} ({s.source_file or 'no file'}), seed {seed}, "
        f"{src.num_frames} frames at {src.rate_hz} Hz",
        f"stereo: {s.stereo.mode}"
        + (" (depth and disparity as the env's pipeline computed them)" if sgbm_pipeline else ""),
    ]
    bounds = u.pose_bounds_xy
    with NativeLogWriter(
        out_dir,
        u.rig,
        src.rate_hz,
        name=f"{s.name}-seed{seed}",
        depth=depth,
        overwrite=overwrite,
        gnss_origin=f"simulated by scenario {s.name!r} (outages applied)",
        bounds_xy=bounds,
        notes=notes,
    ) as w:
        for k in range(src.num_frames):
            f = src.frame(k)
            if f.left is None:
                raise InvalidValueError(f"frame {k}: the source gave no left image to export")
            depth_m = f.depth_m
            disp = f.disparity_px
            if depth_m is None and disp is None:
                st = u.pipeline.process(f)
                depth_m, disp = st.depth_m, st.disparity_px
            g = f.gnss
            w.add_frame(
                f.t_s,
                f.world_T_vehicle_true,
                f.left,
                right=f.right,
                depth_m=None if depth_m is None else np.asarray(depth_m, np.float32),
                disparity_px=None if disp is None else np.asarray(disp, np.float32),
                gnss=(bool(g.valid), g.position_m, g.rpy_rad, float(g.sigma_m)),
                odometry=(float(f.speed_mps), float(f.yaw_rate_rps)),
            )
    return Path(out_dir)
