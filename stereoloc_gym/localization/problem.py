"""The localization problem of one frame: what a tracker may use, and nothing more.

:class:`LocalizationProblem` exposes the batched depth cost of candidate vehicle
poses, a counter of evaluations (budgets are counted in evaluations, never in wall
time), the frame's prior (previous estimates, GNSS-INS reading when there is one,
odometry) and access to the map: virtual images and depth at any pose. Ground
truth is never reachable from it, and every way to a cost value (the cost, the
virtual depth at the cost's cells, a virtual view) is counted against the budget.
:func:`make_problem` assembles one from a frame's sensor data.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

import numba
import numpy as np
from numpy.typing import NDArray

from stereoloc_gym.config.schema import CostConfig
from stereoloc_gym.core.rig import StereoRig
from stereoloc_gym.errors import InvalidValueError, ServiceUnavailableError, StereoLocError
from stereoloc_gym.localization.cost import ObservedGrid, depth_cost, pool_observation
from stereoloc_gym.maps.model import MapModel
from stereoloc_gym.render.renderer import CameraView, MapRenderer
from stereoloc_gym.sensing.frames import SensorFrame
from stereoloc_gym.sensing.laser import LaserScan
from stereoloc_gym.sensing.pipeline import ProcessedStereo

#: Virtual depth backends of the cost.
COST_BACKENDS = ("pyrender", "fast")


class BudgetExceededError(StereoLocError, RuntimeError):
    """More cost evaluations were requested than the frame's budget allows."""


class BackendError(StereoLocError, ValueError):
    """An unknown cost backend was asked for; the message names it and where it came from."""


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


def _check_poses(world_T_vehicle: NDArray[np.float64], what: str = "cost()") -> NDArray[np.float64]:
    """``(N, 4, 4) float64`` validated rigid poses (a single ``(4, 4)`` is ``N = 1``)."""
    T = np.asarray(world_T_vehicle, dtype=np.float64)
    if T.ndim == 2:
        T = T[None]
    if T.ndim != 3 or T.shape[1:] != (4, 4):
        raise InvalidValueError(
            f"{what} takes (N, 4, 4) poses, got shape {np.shape(world_T_vehicle)}"
        )
    defects = _pose_defects(T)
    if defects.any():
        bad = np.flatnonzero(defects == 1)
        if len(bad):
            raise InvalidValueError(f"{what} got non-finite poses at batch indices {bad[:10]}")
        i = int(np.flatnonzero(defects)[0])
        raise InvalidValueError(f"{what} got a non-rigid transform at batch index {i}")
    return T


def check_backend(name: str, *, noun: str = "cost backend", key: str = "") -> str:
    """``name`` if it is one of :data:`COST_BACKENDS`.

    Args:
        name: the backend asked for.
        noun: what the message calls it.
        key: the scenario key it came from, put in front of the message.

    Raises:
        BackendError: naming the backend, where it came from and the known ones.
    """
    if name not in COST_BACKENDS:
        where = f"{key}: " if key else ""
        raise BackendError(
            f"{where}unknown {noun} {name!r}; expected one of {', '.join(COST_BACKENDS)}"
        )
    return name


def resolve_backend(backend: str | None, cost_config: CostConfig) -> str:
    """The cost backend a frame's problem uses: ``backend`` if given, else the
    scenario's ``cost.backend``.

    Args:
        backend: ``"pyrender"``, ``"fast"`` or ``None``.
        cost_config: the scenario's cost section.

    Returns:
        One of :data:`COST_BACKENDS`.

    Raises:
        BackendError: an unknown backend (naming where it came from).
    """
    if backend is not None:
        return check_backend(backend, noun="backend")
    return check_backend(cost_config.backend, noun="backend", key="cost.backend")


def _read_only(a: NDArray[Any]) -> NDArray[Any]:
    """A read-only view of ``a`` (the caller's array stays writeable)."""
    v = a.view()
    v.flags.writeable = False
    return v


@dataclass(frozen=True)
class FrameSensors:
    """The frame's raw sensor data beyond depth, for whole-approach trackers.

    Attributes:
        scenario: the scenario's name (named in the errors of missing services).
        left, right: ``(H, W, 3) uint8`` rectified camera images, a callable that
            renders one on first use, or ``None`` where the source has none (a
            depth-only log).
        laser: builds the frame's 2D laser scan on first use (``None``: the scenario
            has no laser).
    """

    scenario: str
    left: NDArray[np.uint8] | Callable[[], NDArray[np.uint8]] | None = None
    right: NDArray[np.uint8] | Callable[[], NDArray[np.uint8]] | None = None
    laser: Callable[[], LaserScan] | None = None


class _Counter:
    """Evaluations spent on one frame's problem, shared by its variants."""

    __slots__ = ("spent",)

    def __init__(self) -> None:
        self.spent = 0


class LocalizationProblem:
    """One frame's localization problem.

    Every way to a cost value is counted, one evaluation per candidate pose, and
    refused past ``max_evaluations``: :meth:`cost`, :meth:`virtual_depth_at_cells` and
    :meth:`render_virtual`. The renderer, the fast backend and the pooled observation
    are private (the object has fixed slots and read-only properties, and is not a
    dataclass to be copied with a fresh counter); :meth:`variant` gives the same frame
    with another backend or cost configuration that spends the same budget. The rest
    is data: :attr:`prior`, :attr:`rig`, the observation (:attr:`depth_m`,
    :attr:`mask`, read-only views; :attr:`cells`, :attr:`used_cells`, copies), and
    :attr:`map` for trackers that work on the map's geometry themselves.

    Each problem object counts its own evaluations: ``StereoLoc-v0``'s ``problem()``
    called again with another ``max_evaluations`` builds a new problem with its own
    counter.

    Args:
        prior: see :class:`Prior`.
        rig: the tracker's stereo rig (full resolution; its ``vehicle_T_camera`` may be
            a calibrated one).
        depth_m: ``(H, W) float32`` observed stereo depth, metres, 0 where invalid.
        mask: ``(H, W) bool`` pixels the cost uses (valid and kept by pruning).
        observed: the observation pooled to the cost grid
            (:func:`~stereoloc_gym.localization.cost.pool_observation`).
        cost_config: the scenario's cost section.
        renderer: the prior map's renderer (virtual depth of the ``"pyrender"``
            backend, virtual views).
        max_evaluations: budget of cost evaluations for this frame, or ``None``.
        backend: virtual depth backend of :meth:`cost`: ``"pyrender"`` (reference)
            or ``"fast"`` (virtual depth at the sampled cells only: ray casting for
            mesh maps, point splats for point maps).
        caster_factory: builds (once) the object serving ``"fast"`` (a
            :class:`~stereoloc_gym.fast.raycast.RayCaster` or
            :class:`~stereoloc_gym.fast.pointcast.PointCaster`); ``None``: no fast
            backend.
        sensors: the frame's camera images and laser scan (:attr:`left_image`,
            :attr:`right_image`, :attr:`laser_scan`); ``None``: neither.

    Raises:
        ValueError: an unknown backend or a negative budget.
    """

    __slots__ = (
        "_backend", "_caster_factory", "_cost_config", "_counter", "_depth_m", "_mask",
        "_max_evaluations", "_observed", "_prior", "_renderer", "_rig", "_cache", "_sensors",
    )  # fmt: skip

    def __init__(
        self,
        *,
        prior: Prior,
        rig: StereoRig,
        depth_m: NDArray[np.float32],
        mask: NDArray[np.bool_],
        observed: ObservedGrid,
        cost_config: CostConfig,
        renderer: MapRenderer,
        max_evaluations: int | None = None,
        backend: str = "pyrender",
        caster_factory: Callable[[], Any] | None = None,
        sensors: FrameSensors | None = None,
    ) -> None:
        check_backend(backend)
        if max_evaluations is not None and max_evaluations < 0:
            raise InvalidValueError(
                f"max_evaluations must be >= 0 or None, got {max_evaluations!r}"
            )
        self._prior = prior
        self._rig = rig
        self._depth_m = _read_only(np.asarray(depth_m))
        self._mask = _read_only(np.asarray(mask))
        self._observed = observed
        self._cost_config = cost_config
        self._renderer = renderer
        self._max_evaluations = None if max_evaluations is None else int(max_evaluations)
        self._backend = backend
        self._caster_factory = caster_factory
        self._counter = _Counter()
        self._sensors = sensors
        self._cache: dict[str, Any] = {}  # sensor data made on first use

    def __repr__(self) -> str:
        return (
            f"LocalizationProblem(frame={self._prior.frame}, backend={self._backend!r}, "
            f"evaluations={self.evaluations}, max_evaluations={self._max_evaluations}, "
            f"cells={len(self._observed.cells)})"
        )

    # ------------------------------------------------------------------ data
    @property
    def prior(self) -> Prior:
        """What is known before searching (see :class:`Prior`)."""
        return self._prior

    @property
    def rig(self) -> StereoRig:
        """The tracker's stereo rig (full resolution)."""
        return self._rig

    @property
    def depth_m(self) -> NDArray[np.float32]:
        """``(H, W) float32`` observed stereo depth, metres, 0 where invalid (read-only)."""
        return self._depth_m

    @property
    def mask(self) -> NDArray[np.bool_]:
        """``(H, W) bool`` pixels the cost uses: valid and kept by pruning (read-only)."""
        return self._mask

    @property
    def cost_config(self) -> CostConfig:
        """The cost section the cost is computed with."""
        return self._cost_config

    @property
    def backend(self) -> str:
        """Virtual depth backend of :meth:`cost`: ``"pyrender"`` or ``"fast"``."""
        return self._backend

    @property
    def cells(self) -> NDArray[np.int64]:
        """``(M, 2) int64`` ``(row, col)`` cost-grid cells the cost evaluates (a copy)."""
        return self._observed.cells.copy()

    @property
    def used_cells(self) -> NDArray[np.bool_]:
        """``(h, w) bool`` cost-grid cells with a valid, unpruned observation (a copy);
        :attr:`cells` is these, stride-subsampled to at most ``cost.sample_cells``."""
        return self._observed.used.copy()

    @property
    def map(self) -> MapModel:
        """The prior map (mesh or point cloud) for trackers that work on geometry."""
        return self._renderer.map

    def _need(self, service: str, present: bool) -> None:
        if not present:
            scen = self._sensors.scenario if self._sensors is not None else "this problem"
            raise ServiceUnavailableError(
                f"frame {self._prior.frame}: {scen} gives no {service!r} service"
            )

    @property
    def left_image(self) -> NDArray[np.uint8]:
        """``(H, W, 3) uint8`` rectified left camera image (read-only).

        Raises:
            ServiceUnavailableError: the source has no images (a depth-only log).
        """
        s = self._sensors
        self._need("images", s is not None and s.left is not None)
        assert s is not None and s.left is not None
        if callable(s.left):
            if "left" not in self._cache:
                self._cache["left"] = np.asarray(s.left())
            return _read_only(self._cache["left"])
        return _read_only(s.left)

    @property
    def right_image(self) -> NDArray[np.uint8]:
        """``(H, W, 3) uint8`` rectified right camera image (read-only).

        Raises:
            ServiceUnavailableError: the source has no right image.
        """
        s = self._sensors
        self._need("images", s is not None and s.right is not None)
        assert s is not None and s.right is not None
        if callable(s.right):
            if "right" not in self._cache:
                self._cache["right"] = np.asarray(s.right())
            return _read_only(self._cache["right"])
        return _read_only(s.right)

    @property
    def laser_scan(self) -> LaserScan:
        """The frame's horizontal 2D laser scan (simulated once, on first use).

        Raises:
            ServiceUnavailableError: the scenario has no laser.
        """
        s = self._sensors
        self._need("laser", s is not None and s.laser is not None)
        assert s is not None and s.laser is not None
        if "laser" not in self._cache:
            self._cache["laser"] = s.laser()
        return self._cache["laser"]

    # ------------------------------------------------------------------ budget
    @property
    def max_evaluations(self) -> int | None:
        """Budget of cost evaluations of this frame, ``None`` when unlimited."""
        return self._max_evaluations

    @property
    def evaluations(self) -> int:
        """Cost evaluations spent on this frame so far (one per candidate pose),
        through this problem and its :meth:`variant` s."""
        return self._counter.spent

    @property
    def remaining(self) -> int | None:
        """Evaluations left in the budget, ``None`` when unlimited."""
        if self._max_evaluations is None:
            return None
        return max(0, self._max_evaluations - self._counter.spent)

    def _spend(self, n: int) -> None:
        """Count ``n`` evaluations, or refuse them all past the budget."""
        spent = self._counter.spent
        if self._max_evaluations is not None and spent + n > self._max_evaluations:
            raise BudgetExceededError(
                f"frame {self._prior.frame}: {spent} + {n} evaluations exceed the "
                f"budget of {self._max_evaluations}"
            )
        self._counter.spent = spent + n

    def variant(
        self, *, backend: str | None = None, cost_config: CostConfig | None = None
    ) -> LocalizationProblem:
        """The same frame's problem with another backend or cost configuration.

        The variant spends this problem's budget: both count into one evaluation
        counter, so a variant is never a way around the budget.

        Args:
            backend: ``"pyrender"`` or ``"fast"``; ``None`` keeps this one's.
            cost_config: e.g. another ``comparison``; ``None`` keeps this one's.

        Returns:
            A :class:`LocalizationProblem` sharing the observation, the map, the
            budget and the counter.

        Raises:
            ValueError: an unknown backend.
        """
        if backend is not None:
            check_backend(backend)
        new = object.__new__(LocalizationProblem)
        for name in self.__slots__:
            object.__setattr__(new, name, getattr(self, name))
        if backend is not None:
            new._backend = backend
        if cost_config is not None:
            new._cost_config = cost_config
        return new

    # ------------------------------------------------------------------ cost
    def cost(self, world_T_vehicle: NDArray[np.float64]) -> NDArray[np.float64]:
        """Depth cost of candidate vehicle poses.

        Args:
            world_T_vehicle: ``(N, 4, 4)`` candidate poses (a single ``(4, 4)`` is
                taken as ``N = 1``).

        Returns:
            ``(N,) float64`` truncated mean disparity residual in pixels (see
            :mod:`stereoloc_gym.localization.cost`); lower is better. Counts ``N``
            evaluations.

        Raises:
            ValueError: malformed or non-finite poses.
            BudgetExceededError: the batch would exceed ``max_evaluations``.
        """
        T = _check_poses(world_T_vehicle)
        self._spend(len(T))
        virtual = self._virtual_at_cells(T, self._backend)
        return depth_cost(
            self._observed,
            virtual,
            fx=self._rig.fx,
            baseline_m=self._rig.baseline_m,
            max_depth_m=self._rig.max_depth_m,
            cfg=self._cost_config,
            map_kind=self._renderer.map.kind,
        )

    def virtual_depth_at_cells(
        self, world_T_vehicle: NDArray[np.float64], backend: str | None = None
    ) -> NDArray[np.float32]:
        """Virtual depth of the map at the cost's sampled cells (:attr:`cells`).

        It is what the cost compares against, so each pose counts as one evaluation.

        Args:
            world_T_vehicle: ``(N, 4, 4)`` vehicle poses (a ``(4, 4)`` is ``N = 1``).
            backend: ``"pyrender"`` or ``"fast"``; default: the problem's backend.

        Returns:
            ``(N, M) float32`` z-depth, metres, 0 where the map has no surface.

        Raises:
            ValueError: malformed poses or an unknown backend.
            BudgetExceededError: the poses would exceed ``max_evaluations``.
        """
        which = check_backend(backend or self._backend)
        T = _check_poses(world_T_vehicle, "virtual_depth_at_cells()")
        self._spend(len(T))
        return self._virtual_at_cells(T, which)

    def _virtual_at_cells(self, T: NDArray[np.float64], which: str) -> NDArray[np.float32]:
        """Virtual depth of already validated and counted ``(N, 4, 4)`` poses."""
        cams = T @ self._rig.vehicle_T_camera
        if which == "fast":
            if self._caster_factory is None:
                raise InvalidValueError(
                    "backend 'fast' requested but the problem has no fast backend"
                )
            return self._caster_factory().depth_at_cells(cams, self._observed.cells)
        return self._renderer.depth_at_cells(cams, self._observed.cells)

    def render_virtual(
        self, world_T_vehicle: NDArray[np.float64], *, full_resolution: bool = True
    ) -> CameraView:
        """Virtual left-camera image and depth of the map at one vehicle pose.

        The virtual depth is what the cost compares against, so the view counts as
        one evaluation.

        Args:
            world_T_vehicle: ``(4, 4)`` (or ``(1, 4, 4)``) vehicle pose.
            full_resolution: render at the rig's resolution, else at the cost grid's.

        Returns:
            The :class:`~stereoloc_gym.render.renderer.CameraView` (color, z-depth in
            metres).

        Raises:
            ValueError: not exactly one well-formed pose.
            BudgetExceededError: the view would exceed ``max_evaluations``.
        """
        T = _check_poses(world_T_vehicle, "render_virtual()")
        if len(T) != 1:
            raise InvalidValueError(f"render_virtual() takes one pose, got {len(T)}")
        self._spend(1)
        cam = T[0] @ self._rig.vehicle_T_camera
        return self._renderer.view(cam, full_resolution=full_resolution)


def make_problem(
    frame: SensorFrame,
    stereo: ProcessedStereo,
    renderer: MapRenderer,
    rig: StereoRig,
    cost_config: CostConfig,
    *,
    dt_s: float,
    previous_estimates: NDArray[np.float64] | None = None,
    max_evaluations: int | None = None,
    backend: str = "pyrender",
    caster_factory: Callable[[], Any] | None = None,
    sensors: FrameSensors | None = None,
) -> LocalizationProblem:
    """One frame's problem from its sensor data: pool the observation, build the prior.

    Args:
        frame: the sensor frame (its index, time, GNSS-INS reading and odometry are
            used; its ground truth is not).
        stereo: the frame's processed stereo (disparity and the pixels kept).
        renderer: the prior map's renderer; its ``factor`` and ``small_rig`` define
            the cost grid.
        rig: the tracker's rig (full resolution; its focal length and baseline pool
            the disparity, its ``vehicle_T_camera`` places the virtual camera).
        cost_config: the scenario's cost section.
        dt_s: time since the previous frame, seconds.
        previous_estimates: ``(k, 4, 4)`` the last ``k <= 2`` estimates, oldest first;
            ``None`` or empty at the first frame.
        max_evaluations: the frame's budget, ``None`` for unlimited.
        backend: ``"pyrender"`` or ``"fast"``.
        caster_factory: builds the fast backend (needed for ``backend="fast"``).
        sensors: the frame's images and laser for whole-approach trackers.

    Returns:
        The frame's :class:`LocalizationProblem`.
    """
    grid = (renderer.small_rig.height, renderer.small_rig.width)
    observed = pool_observation(
        stereo.disparity_px,
        stereo.keep,
        renderer.factor,
        grid,
        fx=rig.fx,
        baseline_m=rig.baseline_m,
        cfg=cost_config,
    )
    prev = np.zeros((0, 4, 4)) if previous_estimates is None else previous_estimates
    g = frame.gnss
    prior = Prior(
        frame=frame.index,
        t_s=frame.t_s,
        dt_s=dt_s,
        previous_estimates=np.asarray(prev, dtype=np.float64).reshape(-1, 4, 4),
        gnss_valid=g.valid,
        gnss_world_T_vehicle=g.world_T_vehicle,
        gnss_sigma_m=g.sigma_m,
        speed_mps=frame.speed_mps,
        yaw_rate_rps=frame.yaw_rate_rps,
    )
    return LocalizationProblem(
        prior=prior,
        rig=rig,
        depth_m=stereo.depth_m,
        mask=stereo.keep,
        observed=observed,
        cost_config=cost_config,
        renderer=renderer,
        max_evaluations=max_evaluations,
        backend=backend,
        caster_factory=caster_factory,
        sensors=sensors,
    )
