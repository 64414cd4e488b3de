"""Whole-approach trackers: the protocol, what they know before the drive, map services.

A *tracker* is a whole approach to localization. Per episode it is built with what is
known before the drive (:class:`TrackerContext`: the rig, the frame rate, the tracking
configuration and the :class:`MapServices`); per frame it takes the frame's
:class:`~stereoloc_gym.localization.problem.LocalizationProblem` (depth, mask, the
prior with GNSS-INS, odometry and time, the camera images and the laser scan where the
scenario has them) and returns a ``world_T_vehicle`` estimate with an info dict. It
never sees the truth.

Every tracker of the package plays the same frame protocol
(:class:`~stereoloc_gym.tracking.policy.BootstrapPolicy`: GNSS-INS bootstrap frames
through the Kalman filter, then tracked frames, re-bootstrap when GNSS returns), so
every leaderboard row is scored on the same frames. The depth tracker
(:class:`~stereoloc_gym.tracking.tracker.Tracker` with any registered optimizer) is
one tracker of this kind; :class:`WholeTracker` is the base of the others: subclass
it, set ``name`` and ``requires``, and implement :meth:`WholeTracker.track`::

    class MyTracker(WholeTracker):
        name = "my_tracker"
        requires = frozenset({"images", "virtual_view"})

        def reset(self, context):           # once per episode, before the drive
            self.k = context.rig.K

        def track(self, problem, initialize):
            pred = self.odometry_prediction(problem)
            ...
            return TrackOutput(world_T_vehicle, {"matches": 120})

    register_tracker("my_tracker", MyTracker)   # or the entry-point group

Services (:data:`SERVICES`): ``images`` (the frame's camera images), ``laser`` (the
frame's horizontal 2D scan), ``virtual_view`` (image and depth of the map at any
pose), ``virtual_scan`` (the scan the map gives at any pose), ``mapping_drive`` (a
second, earlier pass through the same streets, for trackers that build their own
map). A tracker whose ``requires`` names a service the scenario cannot give fails at
construction with :class:`~stereoloc_gym.errors.ServiceUnavailableError`, naming the
service, the tracker and the scenario.
"""

from __future__ import annotations

import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from typing import Any, ClassVar

import numpy as np
from numpy.typing import NDArray

from stereoloc_gym.config.schema import TrackerConfig
from stereoloc_gym.core.geometry import perturb
from stereoloc_gym.core.rig import StereoRig
from stereoloc_gym.errors import InvalidValueError, ServiceUnavailableError, StateError
from stereoloc_gym.localization.problem import LocalizationProblem
from stereoloc_gym.maps.model import MapModel
from stereoloc_gym.render.renderer import CameraView
from stereoloc_gym.sensing.laser import LaserConfig, LaserScan
from stereoloc_gym.sources.mapping import MappingDrive, MappingFrame
from stereoloc_gym.tracking.task import odometry_delta
from stereoloc_gym.tracking.tracker import Tracker, TrackStep

FloatArray = NDArray[np.float64]

#: The services a scenario may give a tracker (see the module docstring).
SERVICES = ("images", "laser", "virtual_view", "virtual_scan", "mapping_drive")


class MapServices:
    """What the prior map (and the scenario) can do for a tracker, before and during
    the drive. Built by the env (:meth:`StereoLocEnv.tracker_context`).

    Args:
        scenario: the scenario's name (named in errors).
        map_model: the prior map.
        available: the services the scenario gives (:data:`SERVICES`).
        view: ``(world_T_camera (4, 4), full_resolution) -> CameraView`` of the map.
        vehicle_T_camera: ``(4, 4)`` the tracker's camera mount.
        laser_config: the scanner, where the scenario has one.
        scan: ``world_T_laser (4, 4) -> LaserScan`` of the map, where it can give one.
        mapping_drive: builds the mapping drive (called once, on first use).
    """

    def __init__(
        self,
        *,
        scenario: str,
        map_model: MapModel,
        available: Sequence[str],
        view: Callable[[FloatArray, bool], CameraView] | None,
        vehicle_T_camera: FloatArray,
        laser_config: LaserConfig | None = None,
        scan: Callable[[FloatArray], LaserScan] | None = None,
        mapping_drive: Callable[[], MappingDrive] | None = None,
    ) -> None:
        unknown = sorted(set(available) - set(SERVICES))
        if unknown:
            raise InvalidValueError(f"unknown services {unknown}; known: {', '.join(SERVICES)}")
        self.scenario = scenario
        self._map = map_model
        self._available = frozenset(available)
        self._view = view
        self._vehicle_T_camera = np.array(vehicle_T_camera, dtype=np.float64)
        self.laser_config = laser_config
        self._scan = scan
        self._mapping_factory = mapping_drive
        self._mapping: MappingDrive | None = None

    @property
    def map(self) -> MapModel:
        """The prior map (mesh or point cloud)."""
        return self._map

    @property
    def available(self) -> frozenset[str]:
        """The services this scenario gives."""
        return self._available

    def require(self, service: str, who: str) -> None:
        """Raise :class:`ServiceUnavailableError` unless ``service`` is available.

        Args:
            service: one of :data:`SERVICES`.
            who: the tracker asking (named in the message).
        """
        if service not in SERVICES:
            raise InvalidValueError(f"{who}: unknown service {service!r}; known: {SERVICES}")
        if service not in self._available:
            raise ServiceUnavailableError(
                f"tracker {who!r} needs the {service!r} service, which scenario "
                f"{self.scenario!r} cannot give (it gives: "
                f"{', '.join(sorted(self._available)) or 'none'})"
            )

    def virtual_view(
        self, world_T_vehicle: FloatArray, *, full_resolution: bool = True
    ) -> CameraView:
        """Virtual left-camera image and z-depth of the map at a vehicle pose.

        Args:
            world_T_vehicle: ``(4, 4)`` vehicle pose.
            full_resolution: the rig's resolution, else the cost grid's.

        Returns:
            The :class:`~stereoloc_gym.render.renderer.CameraView` (``color`` uint8 RGB,
            ``depth_m`` float32 z-depth in metres, 0 where the map has no surface).
        """
        self.require("virtual_view", "virtual_view()")
        assert self._view is not None
        T = np.asarray(world_T_vehicle, dtype=np.float64).reshape(4, 4)
        return self._view(T @ self._vehicle_T_camera, full_resolution)

    def virtual_scan(self, world_T_vehicle: FloatArray) -> LaserScan:
        """The scan the map gives at a vehicle pose (the laser's virtual counterpart).

        Args:
            world_T_vehicle: ``(4, 4)`` vehicle pose.
        """
        self.require("virtual_scan", "virtual_scan()")
        assert self._scan is not None and self.laser_config is not None
        T = np.asarray(world_T_vehicle, dtype=np.float64).reshape(4, 4)
        return self._scan(T @ self.laser_config.vehicle_T_laser)

    def mapping_drive(self) -> MappingDrive:
        """The mapping drive (recorded on the first call, then kept)."""
        self.require("mapping_drive", "mapping_drive()")
        if self._mapping is None:
            assert self._mapping_factory is not None
            self._mapping = self._mapping_factory()
        return self._mapping


@dataclass(frozen=True)
class TrackerContext:
    """What a tracker knows before the drive.

    Attributes:
        scenario: the scenario's name.
        rig: the tracker's stereo rig (full resolution; its ``vehicle_T_camera`` may be
            a calibrated one).
        rate_hz: frame rate of the episode.
        config: the scenario's tracking configuration (bootstrap frames, budget, the
            largest plausible motion).
        services: the map services.
        frames: frames scheduled in the episode.
    """

    scenario: str
    rig: StereoRig
    rate_hz: float
    config: TrackerConfig
    services: MapServices
    frames: int = 0

    @property
    def dt_s(self) -> float:
        """Frame period, seconds."""
        return 1.0 / self.rate_hz


@dataclass(frozen=True)
class TrackOutput:
    """A whole-approach tracker's answer for one tracked frame.

    Attributes:
        world_T_vehicle: ``(4, 4)`` the pose estimate.
        info: what the tracker reports (matches, inliers, iterations, fallbacks);
            JSON-friendly values.
    """

    world_T_vehicle: FloatArray
    info: dict[str, Any] = field(default_factory=dict)


class WholeTracker(Tracker):
    """Base of the whole-approach trackers (see the module docstring).

    Bootstrap and re-bootstrap frames are the Kalman filter's, as for every tracker;
    :meth:`track` estimates each tracked frame. Subclasses set ``name``,
    ``requires``, ``defaults`` (their parameters) and implement :meth:`track`;
    :meth:`reset` and :meth:`on_initialize` are optional hooks.

    Args:
        context: what is known before the drive.
        rng: the tracker's only source of randomness.
        **params: parameters overriding :attr:`defaults`.

    Attributes:
        context: the episode's :class:`TrackerContext`.
        rng: the tracker's Generator.
        params: the tracker's parameters (``defaults`` updated by ``params``).
    """

    name: ClassVar[str] = ""
    requires: ClassVar[frozenset[str]] = frozenset()
    defaults: ClassVar[dict[str, Any]] = {}
    counts_evaluations = False

    def __init__(self, context: TrackerContext, rng: np.random.Generator, **params: Any) -> None:
        if not self.name:
            raise StateError(f"{type(self).__name__} has no tracker name (set the class's name)")
        self.check(context, params, self.name)
        self._start_episode(context.config)
        self.optimizer_name = self.name
        self.optimizer = None
        self.context = context
        self.rng = rng
        self.params = {**self.defaults, **params}
        self.reset(context)

    @classmethod
    def check(cls, context: TrackerContext, params: dict[str, Any], name: str) -> None:
        """Refuse unknown parameters and services the scenario cannot give, without
        building the tracker (its :meth:`reset` may need the episode).

        Raises:
            InvalidValueError: naming the tracker and the unknown parameters.
            ServiceUnavailableError: naming the service, the tracker and the scenario.
        """
        unknown = sorted(set(params) - set(cls.defaults))
        if unknown:
            raise InvalidValueError(
                f"tracker {name!r}: unknown parameters {unknown}; known: "
                f"{sorted(cls.defaults) or 'none'}"
            )
        for service in sorted(cls.requires):
            context.services.require(service, name)

    # ------------------------------------------------------------------ hooks
    def reset(self, context: TrackerContext) -> None:
        """Prepare the episode (build or load a map, precompute); default: nothing."""

    def on_initialize(self, frame: int) -> None:
        """Called at each (re)initialisation from the Kalman state; default: nothing."""

    def track(self, problem: LocalizationProblem, initialize: bool) -> TrackOutput:
        """Estimate one tracked frame.

        Args:
            problem: the frame's problem (prior, depth, images, scan, map).
            initialize: the tracker was (re)initialised from the Kalman state at this
                frame (:attr:`estimate` is then the Kalman pose).

        Returns:
            The :class:`TrackOutput`.
        """
        raise StateError(f"{type(self).__name__} does not implement track()")

    # ------------------------------------------------------------------ helpers
    def odometry_prediction(self, problem: LocalizationProblem) -> FloatArray:
        """``(4, 4)`` the previous estimate moved by the frame's odometry arc."""
        p = problem.prior
        prev = self._history[-1]
        return perturb(prev, odometry_delta(p.speed_mps, p.yaw_rate_rps, p.dt_s))

    # ------------------------------------------------------------------ loop
    def _on_initialize(self, frame: int) -> None:
        self.on_initialize(frame)

    def _track(
        self, problem: LocalizationProblem, initialize: bool, box_factor: float, budget: int | None
    ) -> TrackStep:
        p = problem.prior
        before = problem.evaluations
        t0 = time.perf_counter()
        out = self.track(problem, initialize)
        ms = (time.perf_counter() - t0) * 1e3
        T = np.asarray(out.world_T_vehicle, dtype=np.float64)
        if T.shape != (4, 4) or not np.isfinite(T).all():
            raise InvalidValueError(
                f"tracker {self.name!r} returned a non-finite or malformed pose at frame "
                f"{p.frame} (shape {T.shape})"
            )
        spent = problem.evaluations - before
        return TrackStep(
            p.frame, "track", T.copy(), int(spent), ms, None, initialize, 0, dict(out.info)
        )


__all__ = [
    "SERVICES",
    "MapServices",
    "MappingDrive",
    "MappingFrame",
    "TrackOutput",
    "TrackerContext",
    "WholeTracker",
]
