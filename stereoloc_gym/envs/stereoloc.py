"""``StereoLoc-v0``: the caller localizes the vehicle; the env scores every step.

Each step the env hands out the observation of frame ``k`` (stereo depth, the
pruning mask, the GNSS-INS reading and its validity, odometry, optionally the
images), takes the caller's pose estimate of that frame as the action, scores it
against the hidden ground truth and moves on to frame ``k + 1``. Trackers get the
frame's :class:`~stereoloc_gym.localization.problem.LocalizationProblem` from
``env.unwrapped.problem()``.

**Action encoding.** The action is the pose estimate ``[x, y, z, roll, pitch, yaw]``
in the world frame, normalised to ``[-1, 1]`` so that the space is the symmetric,
normalised Box Gymnasium's checker asks for: ``x = cx + a0 * sx`` (``cx, sx`` the
centre and half-extent of the world plus a margin, likewise y; z spans the map's
height range plus a margin, so models at any altitude encode) and angles
``= a3..a5 * pi``. :meth:`StereoLocEnv.encode_pose` and
:meth:`StereoLocEnv.decode_action` convert both ways; float64 keeps sub-millimetre
precision.
"""

from __future__ import annotations

from typing import Any

import gymnasium as gym
import numpy as np
from gymnasium import spaces
from numpy.typing import NDArray

from stereoloc_gym.config.loading import load_scenario
from stereoloc_gym.config.rigs import tracker_rig
from stereoloc_gym.config.schema import Scenario, ScenarioError
from stereoloc_gym.config.validation import validate
from stereoloc_gym.core.geometry import matrix_to_xyzrpy, xyzrpy_to_matrix
from stereoloc_gym.core.metrics import step_errors
from stereoloc_gym.envs.frame_view import FrameSnapshot, FrameView
from stereoloc_gym.errors import InvalidValueError, StateError
from stereoloc_gym.localization.problem import (
    COST_BACKENDS,
    FrameSensors,
    LocalizationProblem,
    make_problem,
    resolve_backend,
)
from stereoloc_gym.render.renderer import MapRenderer
from stereoloc_gym.sensing.frames import SensorFrame
from stereoloc_gym.sensing.laser import LaserConfig
from stereoloc_gym.sensing.pipeline import ProcessedStereo, StereoPipeline
from stereoloc_gym.sources.factory import make_source
from stereoloc_gym.sources.protocol import EpisodeSource

__all__ = ["COST_BACKENDS", "StereoLocEnv"]

_POS_MARGIN_M = 200.0
_Z_MARGIN_M = 100.0
_BIG = 1.0e6


def _height_range(source: EpisodeSource) -> tuple[float, float] | None:
    """Lowest and highest height of the source's map, world and recorded poses, metres."""
    zs: list[NDArray[np.float64]] = []
    m = source.map_model
    parts = list(m.parts) + list(getattr(getattr(source, "world", None), "parts", ()) or ())
    zs += [np.asarray(p.mesh.bounds, dtype=np.float64)[:, 2] for p in parts]
    if m.mesh is not None:
        zs.append(np.asarray(m.mesh.bounds, dtype=np.float64)[:, 2])
    if m.points_m is not None and len(m.points_m):
        zs.append(np.asarray(m.points_m[:, 2], dtype=np.float64))
    rec = getattr(source, "recording", None)
    if rec is not None:
        zs.append(np.asarray(rec.world_T_vehicle, dtype=np.float64)[:, 2, 3])
    z = np.concatenate([np.ravel(v) for v in zs]) if zs else np.zeros(0)
    z = z[np.isfinite(z)]
    return (float(z.min()), float(z.max())) if len(z) else None


def _pose_box(
    bounds_xy: NDArray[np.float64], z_range: tuple[float, float] | None = None
) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    """Centre and half-size of the action's pose box: the xy extent plus
    ``_POS_MARGIN_M``, the height range plus ``_Z_MARGIN_M`` (about 0 without one)."""
    lo, hi = np.asarray(bounds_xy[0], float), np.asarray(bounds_xy[1], float)
    z_lo, z_hi = z_range if z_range is not None else (0.0, 0.0)
    centre = np.array([(lo[0] + hi[0]) / 2, (lo[1] + hi[1]) / 2, (z_lo + z_hi) / 2])
    half = np.array([(hi[0] - lo[0]) / 2, (hi[1] - lo[1]) / 2, 0.0]) + _POS_MARGIN_M
    half[2] = (z_hi - z_lo) / 2 + _Z_MARGIN_M
    return centre, half


#: Streams of the episode seed the mapping drive and the laser's noise draw from (no
#: other draw shifts).
MAPPING_DRIVE_STREAM = 0x6D6170
LASER_STREAM = 0x6C6173


class StereoLocEnv(gym.Env):
    """Map-based stereo localization: the action is the caller's pose estimate.

    Args:
        scenario: a shipped scenario name or a path to a scenario TOML file.
        backend: virtual depth backend of the cost: ``"pyrender"`` (the reference,
            rasterising the cost grid) or ``"fast"`` (Embree ray casting at the sampled
            cells); ``None`` takes the scenario's ``cost.backend``
            (:func:`~stereoloc_gym.localization.problem.resolve_backend`). The cameras
            are always rendered with pyrender.
        render_mode: ``None`` or ``"rgb_array"``.
        images: include the left and right images in the observation.
        source: an :class:`~stereoloc_gym.sources.protocol.EpisodeSource` to replay instead of
            the scenario's own source (its synthetic world, or its log for
            ``world.kind = "log"``) (the scenario still sets the cost, the
            stereo matcher and the divergence threshold).
        **overrides: scenario keys to override (``episode_frames=50``,
            ``stereo={"mode": "noise_model"}`` or ``stereo__mode="noise_model"``).

    Observation (``Dict``):
        ``depth_m`` ``(H, W) float32`` stereo depth, 0 where invalid;
        ``mask`` ``(H, W) uint8`` 1 on pixels the cost uses (valid, not pruned);
        ``gnss`` ``{valid, position_m (3,), rpy_rad (3,), sigma_m (1,)}`` (zeros
        when invalid: check ``valid``); ``odometry`` ``(2,)`` speed m/s and yaw rate
        rad/s; ``t_s`` ``(1,)``; with ``images=True`` also ``left``/``right``.

    Attributes:
        pose_bounds_xy: ``(2, 2)`` ``[[xmin, ymin], [xmax, ymax]]`` world extent the
            action's pose box is built from (the source's ``bounds_xy``, else its
            world's, else +-1 km).
        pose_height_range_m: ``(lowest, highest)`` height of the map, the world and
            the recorded poses (``None`` if the source has none), metres: the pose box
            spans it with 100 m to spare, wherever the model stands (e.g. 400 m up).

    Info: after ``reset`` it describes frame 0; after ``step`` it describes the frame
    just scored: ``frame``, ``t_s``, ``gnss_valid``, ``errors`` (``translation_m``,
    ``rotation_deg``, ``feature_space``) and ``estimate`` (``(4, 4)``).

    Reward: minus the translation error of the estimate, metres.
    Termination: the estimate is more than ``divergence_m`` from the truth.
    Truncation: the last frame of the episode has been scored.
    """

    metadata = {"render_modes": ["rgb_array"], "render_fps": 10}

    def __init__(
        self,
        scenario: str | Scenario = "urban_grid",
        backend: str | None = None,
        render_mode: str | None = None,
        images: bool = False,
        source: EpisodeSource | None = None,
        **overrides: Any,
    ) -> None:
        if render_mode is not None and render_mode not in self.metadata["render_modes"]:
            raise InvalidValueError(
                f"render_mode {render_mode!r} not supported; use one of "
                f"{self.metadata['render_modes']} or None"
            )
        if isinstance(scenario, Scenario):
            if overrides:
                raise ScenarioError("overrides need a scenario name or path, not a Scenario object")
            validate(scenario)  # a Scenario built in code passes the same front door as a file
            self.scenario = scenario
        else:
            self.scenario = load_scenario(scenario, **overrides)
        self.render_mode = render_mode
        self.cost_backend = resolve_backend(backend, self.scenario.cost)
        self.backend = self.cost_backend
        self.images = images
        self.source: EpisodeSource = source or make_source(self.scenario)
        rig = self.source.rig
        self.rig = rig
        # the tracker's cost may use a calibrated vehicle_T_camera; the sensors never do
        self.tracker_rig = tracker_rig(self.scenario, rig)
        self.pipeline = StereoPipeline(self.scenario.stereo, rig)
        self._map_renderer: MapRenderer | None = None
        bounds = getattr(self.source, "bounds_xy", None)
        if bounds is None:
            bounds = getattr(getattr(self.source, "world", None), "bounds_xy", None)
        if bounds is None:
            bounds = np.array([[-1000.0, -1000.0], [1000.0, 1000.0]])
        self.pose_bounds_xy = np.asarray(bounds, dtype=np.float64).copy()
        self.pose_height_range_m = _height_range(self.source)
        self._pose_centre, self._pose_half = _pose_box(
            self.pose_bounds_xy, self.pose_height_range_m
        )

        H, W = rig.height, rig.width
        obs = {
            "depth_m": spaces.Box(0.0, rig.max_depth_m, (H, W), np.float32),
            "mask": spaces.Box(0, 1, (H, W), np.uint8),
            "gnss": spaces.Dict(
                {
                    "valid": spaces.Discrete(2),
                    "position_m": spaces.Box(-_BIG, _BIG, (3,), np.float64),
                    "rpy_rad": spaces.Box(-np.pi, np.pi, (3,), np.float64),
                    "sigma_m": spaces.Box(0.0, 1.0e3, (1,), np.float64),
                }
            ),
            "odometry": spaces.Box(
                np.array([-100.0, -10.0]), np.array([100.0, 10.0]), (2,), np.float64
            ),
            "t_s": spaces.Box(0.0, _BIG, (1,), np.float64),
        }
        if images:
            obs["left"] = spaces.Box(0, 255, (H, W, 3), np.uint8)
            obs["right"] = spaces.Box(0, 255, (H, W, 3), np.uint8)
        self.observation_space = spaces.Dict(obs)
        self.action_space = spaces.Box(-1.0, 1.0, (6,), np.float64)

        self._k = -1
        self._frame: SensorFrame | None = None
        self._stereo: ProcessedStereo | None = None
        self._estimates: list[NDArray[np.float64]] = []
        self._errors: list[dict[str, float]] = []
        self._problem: LocalizationProblem | None = None
        self._view: FrameView | None = None
        self._caster = None
        #: the simulated 2D laser (synthetic worlds) and its virtual counterpart
        self.laser_config = LaserConfig()
        self._map_scanner: Any = None
        self._services: frozenset[str] | None = None
        if self.cost_backend == "fast":
            _ = self.ray_caster  # fail at make() time if the map cannot be ray cast

    # ------------------------------------------------------------------ encoding
    def encode_pose(self, world_T_vehicle: NDArray[np.float64]) -> NDArray[np.float64]:
        """The normalised action for a ``(4, 4)`` pose estimate."""
        v = matrix_to_xyzrpy(world_T_vehicle)
        a = np.concatenate([(v[:3] - self._pose_centre) / self._pose_half, v[3:] / np.pi])
        return np.clip(a, -1.0, 1.0)

    @property
    def pose_box_centre_m(self) -> NDArray[np.float64]:
        """``(3,)`` centre of the box the action space spans, world metres."""
        return self._pose_centre.copy()

    @property
    def pose_box_half_m(self) -> NDArray[np.float64]:
        """``(3,)`` half-size of that box, metres."""
        return self._pose_half.copy()

    def pose_in_box(self, world_T_vehicle: NDArray[np.float64]) -> bool:
        """Whether a ``(4, 4)`` pose lies in the action space's box (an estimate outside
        it cannot be expressed as an action: :meth:`encode_pose` clips it)."""
        p = np.asarray(world_T_vehicle, dtype=np.float64)[:3, 3]
        inside = np.abs(p - self._pose_centre) <= self._pose_half
        return bool(np.isfinite(p).all() and inside.all())

    def decode_action(self, action: NDArray[np.float64]) -> NDArray[np.float64]:
        """The ``(4, 4)`` pose estimate a normalised action stands for."""
        a = np.asarray(action, dtype=np.float64)
        if a.shape != (6,) or not np.isfinite(a).all():
            raise InvalidValueError(f"action must be 6 finite values, got {action!r}")
        xyz = self._pose_centre + a[:3] * self._pose_half
        return xyzrpy_to_matrix(np.concatenate([xyz, a[3:] * np.pi]))

    # ------------------------------------------------------------------ gym API
    def reset(
        self, *, seed: int | None = None, options: dict[str, Any] | None = None
    ) -> tuple[dict[str, Any], dict[str, Any]]:
        super().reset(seed=seed)
        self.source.reset(self.np_random)
        self._estimates = []
        self._errors = []
        self._gnss_fixes: list[NDArray[np.float64]] = []
        self._view = None
        self._load_frame(0)
        return self._observation(), self._info()

    def step(
        self, action: NDArray[np.float64]
    ) -> tuple[dict[str, Any], float, bool, bool, dict[str, Any]]:
        if self._frame is None:
            raise StateError("step() called before reset()")
        if self._k >= self.source.num_frames:
            raise StateError("step() called after the episode ended; call reset()")
        est = self.decode_action(action)
        err = step_errors(est, self._frame.world_T_vehicle_true)
        errors = {
            "translation_m": float(err.translation_m),
            "rotation_deg": float(err.rotation_deg),
            "feature_space": float(err.feature_space),
        }
        info_t = self._frame.t_s
        self._estimates.append(est)
        self._errors.append(errors)
        info_prev = {
            "errors": dict(errors),
            "estimate": est.copy(),
            "frame": self._k,
            "gnss_valid": bool(self._frame.gnss.valid),
        }
        terminated = errors["translation_m"] > self.scenario.divergence_m
        truncated = False
        if self._k + 1 < self.source.num_frames:
            self._load_frame(self._k + 1)
        else:
            self._k += 1
            truncated = not terminated
        info = {"t_s": info_t, **info_prev}
        return self._observation(), -errors["translation_m"], bool(terminated), truncated, info

    # ------------------------------------------------------------------ frames
    def _load_frame(self, k: int) -> None:
        self._k = k
        self._frame = self.source.frame(k)
        self._stereo = self.pipeline.process(self._frame)
        self._problem = None
        if self._frame.gnss.valid:
            self._gnss_fixes.append(self._frame.gnss.position_m.copy())

    def _observation(self) -> dict[str, Any]:
        f, st = self._frame, self._stereo
        assert f is not None and st is not None
        g = f.gnss
        obs: dict[str, Any] = {
            "depth_m": st.depth_m.copy(),
            "mask": st.keep.astype(np.uint8),
            "gnss": {
                "valid": int(g.valid),
                "position_m": np.clip(g.position_m, -_BIG, _BIG),
                "rpy_rad": np.clip(g.rpy_rad, -np.pi, np.pi),
                "sigma_m": np.array([min(g.sigma_m, 1.0e3)]),
            },
            "odometry": np.clip([f.speed_mps, f.yaw_rate_rps], [-100.0, -10.0], [100.0, 10.0]),
            "t_s": np.array([f.t_s]),
        }
        if self.images:
            obs["left"] = np.array(f.left, copy=True)
            obs["right"] = np.array(f.right if f.right is not None else f.left, copy=True)
        return obs

    def _info(self) -> dict[str, Any]:
        f = self._frame
        assert f is not None
        return {
            "frame": min(self._k, self.source.num_frames - 1),
            "t_s": f.t_s,
            "gnss_valid": bool(f.gnss.valid),
        }

    # ------------------------------------------------------------------ trackers
    @property
    def map_renderer(self) -> MapRenderer:
        """The renderer of the prior map (virtual depth at the cost grid)."""
        if self._map_renderer is None:
            cost = self.scenario.cost
            self._map_renderer = MapRenderer(
                self.source.map_model, self.rig, cost.downsample, point_size_px=cost.point_size_px
            )
        return self._map_renderer

    def problem(self, max_evaluations: int | None = None) -> LocalizationProblem:
        """The localization problem of the current frame (cached per frame).

        Args:
            max_evaluations: evaluation budget of the frame; ``None`` for unlimited.

        Returns:
            The frame's :class:`~stereoloc_gym.localization.problem.LocalizationProblem`
            (built by :func:`~stereoloc_gym.localization.problem.make_problem`): the
            same object while the frame and the budget stay the same; another budget
            builds a new problem, which counts its own evaluations.

        Raises:
            RuntimeError: called before ``reset()``.
        """
        if self._frame is None or self._stereo is None:
            raise StateError("problem() called before reset()")
        if self._problem is not None and self._problem.max_evaluations == max_evaluations:
            return self._problem
        self._problem = make_problem(
            self._frame,
            self._stereo,
            self.map_renderer,
            self.tracker_rig,
            self.scenario.cost,
            dt_s=1.0 / self.source.rate_hz,
            previous_estimates=np.array(self._estimates[-2:]).reshape(-1, 4, 4),
            max_evaluations=max_evaluations,
            backend=self.cost_backend,
            caster_factory=lambda: self.ray_caster,
            sensors=self._frame_sensors(),
        )
        return self._problem

    # ------------------------------------------------------------------ services
    def services(self) -> frozenset[str]:
        """The tracker services this env's source gives (see
        :data:`stereoloc_gym.trackers.protocol.SERVICES`): ``virtual_view`` always;
        ``images`` where every frame has both camera images; ``laser`` (simulated in the
        world) and ``mapping_drive`` for a synthetic world; ``virtual_scan`` for a mesh
        map."""
        if self._services is not None:  # the source does not change: computed once
            return self._services
        from stereoloc_gym.sources.synthetic import SyntheticSource

        out = {"virtual_view"}
        if self.source.map_model.kind == "mesh":
            out.add("virtual_scan")
        if isinstance(self.source, SyntheticSource):
            out |= {"images", "mapping_drive", "laser"}
        else:
            rec = getattr(self.source, "recording", None)
            if rec is not None and all(
                f.left is not None and f.right is not None for f in rec.frames
            ):
                out.add("images")
        self._services = frozenset(out)
        return self._services

    def _frame_sensors(self) -> FrameSensors:
        f = self._frame
        assert f is not None
        has = self.services()
        left = f.left if "images" in has else None
        right: Any = f.right if "images" in has else None
        if right is None and "images" in has and hasattr(self.source, "right_image"):
            k_img, src = f.index, self.source
            right = lambda: src.right_image(k_img)  # noqa: E731 (noise-model depth)
        laser = None
        if "laser" in has:
            from stereoloc_gym.sensing.laser_sim import scan_world

            k, source = f.index, self.source
            world_T_laser = f.world_T_vehicle_true @ self.laser_config.vehicle_T_laser
            rng = np.random.default_rng([int(self.np_random_seed) % 2**63, LASER_STREAM, k])

            def laser() -> Any:
                return scan_world(
                    source.world, source.actors, k, world_T_laser, self.laser_config, rng
                )

        return FrameSensors(self.scenario.name, left, right, laser)

    def tracker_context(self) -> Any:
        """What a tracker knows before the drive: a
        :class:`~stereoloc_gym.trackers.protocol.TrackerContext` (rig, rate, tracking
        configuration, map services). Its mapping drive follows the episode's route, so
        ask for it after :meth:`reset`; it is drawn from the episode seed and recorded
        once per episode."""
        from stereoloc_gym.trackers.protocol import MapServices, TrackerContext

        services = MapServices(
            scenario=self.scenario.name,
            map_model=self.source.map_model,
            available=self.services(),
            view=lambda T, full: self.map_renderer.view(T, full_resolution=full),
            vehicle_T_camera=self.tracker_rig.vehicle_T_camera,
            laser_config=self.laser_config,
            scan=self._virtual_scan,
            mapping_drive=self._mapping_drive,
        )
        return TrackerContext(
            scenario=self.scenario.name,
            rig=self.tracker_rig,
            rate_hz=float(self.source.rate_hz),
            config=self.scenario.tracker,
            services=services,
            frames=int(self.source.num_frames),
        )

    def _virtual_scan(self, world_T_laser: NDArray[np.float64]) -> Any:
        if self._map_scanner is None:
            from stereoloc_gym.sensing.laser_sim import map_scanner

            self._map_scanner = map_scanner(self.source.map_model, self.laser_config)
        return self._map_scanner.scan(world_T_laser)

    def _mapping_drive(self) -> Any:
        from stereoloc_gym.sources.mapping import record_mapping_drive

        if self._frame is None:
            raise StateError("the mapping drive follows the episode's route: call reset() first")
        seed = self.np_random_seed
        rng = np.random.default_rng([int(seed) % 2**63, MAPPING_DRIVE_STREAM])
        return record_mapping_drive(self.scenario, self.source.trajectory, rng)

    @property
    def ray_caster(self):
        """The fast backend's ray caster (built once, on first use)."""
        if self._caster is None:
            from stereoloc_gym.fast.select import fast_backend_for

            self._caster = fast_backend_for(self.map_renderer)
        return self._caster

    # ------------------------------------------------------------------ render
    def frame_snapshot(self) -> FrameSnapshot:
        """What the picture of the current frame shows (see :class:`FrameSnapshot`).

        The virtual depth is rendered from the map at the latest estimate, else at the
        frame's GNSS-INS pose when it is valid, with the tracker's ``vehicle_T_camera``.

        Raises:
            RuntimeError: called before ``reset()``.
        """
        f, st = self._frame, self._stereo
        if f is None or st is None:
            raise StateError("frame_snapshot() called before reset()")
        est = self._estimates[-1] if self._estimates else None
        if est is None and f.gnss.valid:
            est = f.gnss.world_T_vehicle
        virtual = None
        if est is not None:
            cam = est @ self.tracker_rig.vehicle_T_camera
            virtual = self.map_renderer.view(cam, full_resolution=False).depth_m
        last = self._errors[-1] if self._errors else None
        return FrameSnapshot(
            frame=f.index,
            t_s=f.t_s,
            gnss_valid=bool(f.gnss.valid),
            left=None if f.left is None else f.left.copy(),
            stereo_depth_m=st.depth_m.copy(),
            stereo_keep=st.keep.copy(),
            max_depth_m=self.rig.max_depth_m,
            virtual_depth_m=virtual,
            estimates_xy=np.array(self._estimates, np.float64).reshape(-1, 4, 4)[:, :2, 3],
            gnss_fixes_xy=np.array(self._gnss_fixes, np.float64).reshape(-1, 3)[:, :2],
            translation_error_m=None if last is None else last["translation_m"],
            rotation_error_deg=None if last is None else last["rotation_deg"],
            true_track_xy=self.source.true_trajectory()[:, :2, 3].copy(),
            track_gnss_valid=np.asarray(self.source.gnss_valid(), bool).copy(),
            world=getattr(self.source, "world", None),
        )

    def render(self) -> NDArray[np.uint8] | None:
        if self.render_mode is None:
            gym.logger.warn("render() called without a render_mode; pass render_mode='rgb_array'")
            return None
        if self._frame is None:
            raise StateError("render() called before reset()")
        if self._view is None:
            self._view = FrameView()
        return self._view.draw(self.frame_snapshot())

    def close(self) -> None:
        if self._map_renderer is not None:
            self._map_renderer.close()
            self._map_renderer = None
        self.source.close()
