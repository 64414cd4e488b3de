"""Checks that a ground-truth trajectory is physically plausible for a road vehicle.

A ground-truth file with a jump (a wrong line, a frame of another drive, a GNSS-INS
reset) would otherwise be scored as a tracker divergence; the readers report it as a
defect of the file instead.
"""

from __future__ import annotations

from collections.abc import Callable

import numpy as np
from numpy.typing import NDArray

from stereoloc_gym.recordings.types import RecordingError

#: Fastest plausible road vehicle, m/s (360 km/h).
MAX_SPEED_MPS = 100.0
#: Step always accepted between two poses, metres (survey noise at a standstill).
STEP_SLACK_M = 1.0

__all__ = ["MAX_SPEED_MPS", "STEP_SLACK_M", "check_pose_steps"]


def check_pose_steps(
    positions_m: NDArray[np.float64],
    t_s: NDArray[np.float64],
    where: Callable[[int], str],
    *,
    max_speed_mps: float = MAX_SPEED_MPS,
) -> None:
    """Refuse a jump between consecutive ground-truth positions.

    A step from pose ``k - 1`` to pose ``k`` is implausible when it is longer than
    ``max_speed_mps * (t[k] - t[k - 1]) + STEP_SLACK_M``.

    Args:
        positions_m: ``(N, 3)`` positions, metres.
        t_s: ``(N,)`` times, seconds, increasing.
        where: ``k -> "file, line L (frame k)"`` for the message.
        max_speed_mps: the fastest speed accepted, m/s.

    Raises:
        RecordingError: naming the first implausible step (where, length, interval and
            the implied speed).
    """
    p = np.asarray(positions_m, dtype=np.float64).reshape(-1, 3)
    if len(p) < 2:
        return
    step = np.linalg.norm(np.diff(p, axis=0), axis=1)
    dt = np.diff(np.asarray(t_s, dtype=np.float64))
    bad = np.flatnonzero(step > max_speed_mps * dt + STEP_SLACK_M)
    if bad.size:
        k = int(bad[0]) + 1
        raise RecordingError(
            f"{where(k)}: the ground truth jumps {step[k - 1]:.1f} m in {dt[k - 1]:.3g} s "
            f"from the previous pose ({step[k - 1] / dt[k - 1]:.0f} m/s; more than "
            f"{max_speed_mps:g} m/s is not a drive): a defect of the pose file"
        )
