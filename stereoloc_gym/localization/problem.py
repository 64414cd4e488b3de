"""The localization problem of one frame: what a tracker may use, and nothing more.

:class:`LocalizationProblem` exposes the batched depth cost of candidate vehicle
poses, a counter of evaluations (budgets are counted in evaluations, never in wall
time), the frame's prior (previous estimates, GNSS-INS reading when there is one,
odometry) and access to the map: virtual images and depth at any pose. Ground
truth is never reachable from it.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Any

import numba
import numpy as np
from numpy.typing import NDArray

from stereoloc_gym.config.schema import CostConfig
from stereoloc_gym.core.rig import StereoRig
from stereoloc_gym.errors import StereoLocError
from stereoloc_gym.localization.cost import ObservedGrid, depth_cost
from stereoloc_gym.maps.model import MapModel
from stereoloc_gym.render.renderer import CameraView, MapRenderer


class BudgetExceededError(StereoLocError, RuntimeError):
    """More cost evaluations were requested than the frame's budget allows."""


@dataclass(frozen=True)
class Prior:
    """What is known about the pose of a frame before searching.

    Attributes:
        frame: frame index in the episode.
        t_s: timestamp, seconds from episode start.
        dt_s: time since the previous frame, seconds.
        previous_estimates: ``(k, 4, 4) float64`` the last ``k <= 2`` pose estimates
            (``world_T_vehicle``), oldest first; empty at the first frame.
        gnss_valid: whether a GNSS-INS reading is available this frame.
        gnss_world_T_vehicle: ``(4, 4)`` pose from the GNSS-INS reading (position
            fix and INS attitude); identity when ``gnss_valid`` is False.
        gnss_sigma_m: reported horizontal 1-sigma of the fix; 0 when invalid.
        speed_mps: odometry forward speed.
        yaw_rate_rps: odometry yaw rate.
    """

    frame: int
    t_s: float
    dt_s: float
    previous_estimates: NDArray[np.float64]
    gnss_valid: bool
    gnss_world_T_vehicle: NDArray[np.float64]
    gnss_sigma_m: float
    speed_mps: float
    yaw_rate_rps: float

    @property
    def world_T_vehicle(self) -> NDArray[np.float64]:
        """The best single prior pose: the last estimate, else the GNSS-INS pose."""
        if len(self.previous_estimates):
            return self.previous_estimates[-1].copy()
        return self.gnss_world_T_vehicle.copy()


@numba.njit(cache=True)
def _pose_defects(T: NDArray[np.float64]) -> NDArray[np.int8]:  # pragma: no cover - compiled
    """Per pose: 0 a rigid transform, 1 a non-finite entry, 2 not rigid (``R R^T`` off
    the identity by more than 1e-6, or a last row other than ``[0, 0, 0, 1]``)."""
    out = np.zeros(T.shape[0], np.int8)
    for n in range(T.shape[0]):
        finite = True
        for i in range(4):
            for j in range(4):
                if not np.isfinite(T[n, i, j]):
                    finite = False
        if not finite:
            out[n] = 1
            continue
        err = 0.0
        for i in range(3):
            for j in range(3):
                s = T[n, i, 0] * T[n, j, 0] + T[n, i, 1] * T[n, j, 1] + T[n, i, 2] * T[n, j, 2]
                err = max(err, abs(s - (1.0 if i == j else 0.0)))
        last = max(abs(T[n, 3, 0]), abs(T[n, 3, 1]), abs(T[n, 3, 2]), abs(T[n, 3, 3] - 1.0))
        if not (err <= 1e-6 and last <= 1e-9):
            out[n] = 2
    return out


def _check_poses(world_T_vehicle: NDArray[np.float64]) -> NDArray[np.float64]:
    T = np.asarray(world_T_vehicle, dtype=np.float64)
    if T.ndim == 2:
        T = T[None]
    if T.ndim != 3 or T.shape[1:] != (4, 4):
        raise ValueError(f"cost() takes (N, 4, 4) poses, got shape {np.shape(world_T_vehicle)}")
    defects = _pose_defects(T)
    if defects.any():
        bad = np.flatnonzero(defects == 1)
        if len(bad):
            raise ValueError(f"cost() got non-finite poses at batch indices {bad[:10]}")
        i = int(np.flatnonzero(defects)[0])
        raise ValueError(f"cost() got a non-rigid transform at batch index {i}")
    return T


@dataclass
class LocalizationProblem:
    """One frame's localization problem.

    Attributes:
        prior: see :class:`Prior`.
        rig: the stereo rig (full resolution).
        depth_m: ``(H, W) float32`` observed stereo depth, 0 where invalid.
        mask: ``(H, W) bool`` pixels the cost uses (valid and kept by pruning).
        max_evaluations: budget of cost evaluations for this frame, or ``None``.
        backend: virtual depth backend of :meth:`cost`: ``"pyrender"`` (reference)
            or ``"fast"`` (virtual depth at the sampled cells only: ray casting for
            mesh maps, point splats for point maps).
        caster_factory: builds (once) the object serving ``"fast"`` (a
            :class:`~stereoloc_gym.raycast.RayCaster` or
            :class:`~stereoloc_gym.pointcast.PointCaster`).
    """

    prior: Prior
    rig: StereoRig
    depth_m: NDArray[np.float32]
    mask: NDArray[np.bool_]
    observed: ObservedGrid
    cost_config: CostConfig
    renderer: MapRenderer = field(repr=False)
    max_evaluations: int | None = None
    backend: str = "pyrender"
    caster_factory: Callable[[], Any] | None = field(default=None, repr=False)
    _evaluations: int = 0

    @property
    def evaluations(self) -> int:
        """Cost evaluations spent on this frame so far (one per candidate pose)."""
        return self._evaluations

    @property
    def map(self) -> MapModel:
        """The prior map (mesh or point cloud) for trackers that work on geometry."""
        return self.renderer.map

    def cost(self, world_T_vehicle: NDArray[np.float64]) -> NDArray[np.float64]:
        """Depth cost of candidate vehicle poses.

        Args:
            world_T_vehicle: ``(N, 4, 4)`` candidate poses (a single ``(4, 4)`` is
                taken as ``N = 1``).

        Returns:
            ``(N,) float64`` truncated mean disparity residual in pixels (see
            :mod:`stereoloc_gym.cost`); lower is better.

        Raises:
            ValueError: malformed or non-finite poses.
            BudgetExceededError: the batch would exceed ``max_evaluations``.
        """
        T = _check_poses(world_T_vehicle)
        n = len(T)
        if self.max_evaluations is not None and self._evaluations + n > self.max_evaluations:
            raise BudgetExceededError(
                f"frame {self.prior.frame}: {self._evaluations} + {n} evaluations exceed the "
                f"budget of {self.max_evaluations}"
            )
        self._evaluations += n
        virtual = self._virtual_at_cells(T, self.backend)
        return depth_cost(
            self.observed,
            virtual,
            fx=self.rig.fx,
            baseline_m=self.rig.baseline_m,
            max_depth_m=self.rig.max_depth_m,
            cfg=self.cost_config,
            map_kind=self.renderer.map.kind,
        )

    def virtual_depth_at_cells(
        self, world_T_vehicle: NDArray[np.float64], backend: str | None = None
    ) -> NDArray[np.float32]:
        """``(N, M)`` virtual depth at the cost's sampled cells (not counted as evaluations).

        Args:
            world_T_vehicle: ``(N, 4, 4)`` vehicle poses.
            backend: ``"pyrender"`` or ``"fast"``; default: the problem's backend.
        """
        return self._virtual_at_cells(_check_poses(world_T_vehicle), backend or self.backend)

    def _virtual_at_cells(self, T: NDArray[np.float64], which: str) -> NDArray[np.float32]:
        """Virtual depth of already validated ``(N, 4, 4)`` poses (the cost's hot path)."""
        cams = T @ self.rig.vehicle_T_camera
        if which == "fast":
            if self.caster_factory is None:
                raise ValueError("backend 'fast' requested but the problem has no fast backend")
            return self.caster_factory().depth_at_cells(cams, self.observed.cells)
        if which != "pyrender":
            raise ValueError(f"unknown cost backend {which!r}; expected 'pyrender' or 'fast'")
        return self.renderer.depth_at_cells(cams, self.observed.cells)

    def render_virtual(
        self, world_T_vehicle: NDArray[np.float64], *, full_resolution: bool = True
    ) -> CameraView:
        """Virtual left-camera image and depth of the map at a vehicle pose.

        Not counted as a cost evaluation: it is the map, not the cost.
        """
        T = _check_poses(world_T_vehicle)[0]
        return self.renderer.view(T @ self.rig.vehicle_T_camera, full_resolution=full_resolution)
