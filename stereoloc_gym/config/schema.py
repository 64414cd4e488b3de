"""The scenario schema: frozen typed dataclasses, one per TOML table.

A scenario names everything an episode needs: the world, the map handed to trackers,
the route, the stereo rig, the sensors with their noise, the GNSS outage script, the
dynamic clutter and the episode length. Units are in the field names.

Every numeric key (``int``, ``float``, and each number of a tuple of them) is declared
with :func:`num`, which records its :class:`Range` in the field's metadata under
:data:`RANGE_KEY`; :func:`stereoloc_gym.config.validation.check_ranges` reads it at
load time, so a key's range is written once, here.
"""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass, field
from typing import Any, Literal

from stereoloc_gym.errors import InvalidTypeError, StereoLocError


class ScenarioError(StereoLocError, ValueError):
    """A scenario file or override is malformed; the message names file and key."""


#: Key of a numeric field's :class:`Range` in ``dataclasses.Field.metadata``.
RANGE_KEY = "range"


@dataclass(frozen=True)
class Range:
    """The values a numeric scenario key accepts: finite, and within the set bounds.

    Attributes:
        gt, ge: exclusive / inclusive lower bound (``None``: none).
        lt, le: exclusive / inclusive upper bound (``None``: none).
    """

    gt: float | None = None
    ge: float | None = None
    lt: float | None = None
    le: float | None = None

    def __post_init__(self) -> None:
        if self.gt is not None and self.ge is not None:
            raise InvalidTypeError("give gt or ge, not both")
        if self.lt is not None and self.le is not None:
            raise InvalidTypeError("give lt or le, not both")

    def describe(self) -> str:
        """The bounds as text: ``"> 0"``, ``">= 1"``, ``"in [0, 1]"``, ``""`` (none)."""
        lo = self.gt if self.gt is not None else self.ge
        hi = self.lt if self.lt is not None else self.le
        if lo is not None and hi is not None:
            left = "(" if self.gt is not None else "["
            right = ")" if self.lt is not None else "]"
            return f"in {left}{_fmt(lo)}, {_fmt(hi)}{right}"
        if lo is not None:
            return f"{'>' if self.gt is not None else '>='} {_fmt(lo)}"
        if hi is not None:
            return f"{'<' if self.lt is not None else '<='} {_fmt(hi)}"
        return ""

    def problem(self, value: float) -> str | None:
        """Why ``value`` is not accepted (``"must be > 0, got 0.0"``), ``None`` if it is."""
        bounds = self.describe()
        if not math.isfinite(value):
            return f"must be finite{f' and {bounds}' if bounds else ''}, got {value!r}"
        ok = (
            (self.gt is None or value > self.gt)
            and (self.ge is None or value >= self.ge)
            and (self.lt is None or value < self.lt)
            and (self.le is None or value <= self.le)
        )
        return None if ok else f"must be {bounds}, got {value!r}"


def _fmt(bound: float) -> str:
    return str(int(bound)) if float(bound).is_integer() else repr(bound)


def num(
    default: Any,
    *,
    gt: float | None = None,
    ge: float | None = None,
    lt: float | None = None,
    le: float | None = None,
) -> Any:
    """A numeric schema field: ``default`` and the :class:`Range` of its values.

    For a tuple field (``tuple[float, float]``, ``tuple[tuple[float, float], ...]``) the
    range applies to every number in it. Every value must be finite.

    Args:
        default: the field's default (a number or a tuple of numbers).
        gt, ge, lt, le: bounds, as for :class:`Range`.

    Returns:
        A ``dataclasses.field`` with the range in its metadata under :data:`RANGE_KEY`.
    """
    return field(default=default, metadata={RANGE_KEY: Range(gt=gt, ge=ge, lt=lt, le=le)})


def field_range(f: dataclasses.Field[Any]) -> Range | None:
    """The :class:`Range` a schema field was declared with (``None``: not numeric)."""
    r = f.metadata.get(RANGE_KEY)
    return r if isinstance(r, Range) else None


@dataclass(frozen=True)
class CityConfig:
    """Parameters of the procedural city generator (``world.kind = "procedural"``).

    ``texture_contrast`` scales every surface texture's grey-level variation about its
    mean (1: the full texture; 0.1: a texture-poor street of near-uniform surfaces, as
    for feature trackers and stereo matching a worst case). The other fields are the
    street grid and its furniture.
    """

    blocks_x: int = num(4, ge=1)
    blocks_y: int = num(3, ge=1)
    block_size_m: float = num(90.0, gt=0)
    street_width_m: float = num(14.0, gt=0)
    sidewalk_width_m: float = num(3.0, ge=0)
    building_height_m: tuple[float, float] = num((8.0, 30.0), gt=0)
    buildings_per_side: tuple[int, int] = num((2, 5), ge=1)
    facade_relief: float = num(1.0, ge=0)
    poles_per_100m: float = num(4.0, ge=0)
    trees_per_100m: float = num(3.0, ge=0)
    parked_cars_per_100m: float = num(4.0, ge=0)
    tunnel_length_m: float = num(0.0, ge=0)
    texture_contrast: float = num(1.0, gt=0, le=1)


@dataclass(frozen=True)
class WorldConfig:
    """Where the static world comes from.

    Attributes:
        kind: ``"procedural"`` (seeded city generator), ``"mesh"`` (a file) or
            ``"cityjson"`` (a CityJSON city model, see
            :mod:`stereoloc_gym.world.cityjson`: projected or geographic CRSs, heights
            wherever the model stands; textured with the project's textures, routes
            along its road surfaces unless ``route.waypoints_xy`` is given, which a
            model without road surfaces needs: it then stands on its terrain or on a
            synthesized ground plane, see :func:`stereoloc_gym.world.city_model.city_world`), or
            ``"log"`` (a recorded drive, see :class:`LogConfig`: the episode replays
            its frames and there is no world to render).
        seed: seed of the generator (and of a city model's textures); the world is
            fixed per scenario, not per episode.
        mesh_file: OBJ/PLY/GLB path for ``kind = "mesh"``, relative to the scenario file.
        cityjson_file: CityJSON path for ``kind = "cityjson"``, relative to the scenario.
        cityjson_lod: level of detail to read (``"1"``, ``"2"``, ``"2.2"``); empty takes
            each object's highest.
        city: generator parameters.
    """

    kind: Literal["procedural", "mesh", "cityjson", "log"] = "procedural"
    seed: int = num(0, ge=0)
    mesh_file: str = ""
    cityjson_file: str = ""
    cityjson_lod: str = ""
    city: CityConfig = field(default_factory=CityConfig)


@dataclass(frozen=True)
class MapConfig:
    """The prior map handed to trackers.

    Attributes:
        kind: ``"mesh"`` (the static mesh itself), ``"points"`` (a point cloud of
            the surfaces seen by a simulated mobile-mapping survey of every street,
            see :mod:`stereoloc_gym.world.survey`; needs a street graph) or ``"file"``
            (a point-cloud file: PLY, PCD, LAS or LAZ, see
            :mod:`stereoloc_gym.world.pointcloud_io`).
        file: the point-cloud file for ``"file"``, relative to the scenario file.
        offset_m: ``[x, y, z]`` metres added to the file's points to put them in the
            world frame, for ``"file"``.
        points_per_m2: survey density on visible surfaces for ``"points"`` (the
            union of the survey's scans is thinned on a voxel grid of edge
            ``1 / sqrt(points_per_m2)`` metres).
        noise_m: isotropic survey noise (1-sigma, metres) for ``"points"``.
        max_range_m: survey sensor range (3D distance, metres) for ``"points"``.
        survey_step_m: distance between survey stops along each street, metres.
        survey_height_m: survey sensor height above the ground, metres.
        survey_up_deg: how far above the horizon the survey sensor sees, degrees
            (like a 360-degree lidar's upper field of view; it sees as far below).
        voxel_m: voxel edge of the maps built from a log (``"stereo"``,
            ``"lidar"``), metres: one point is kept per occupied voxel.
        mapping_stride: a stereo map uses every ``mapping_stride``-th of its frames.
        mapping_min_views: a stereo map keeps the voxels seen by at least this many
            of those frames (removes matching outliers).

    Map kinds built from a log (``world.kind = "log"``, see
    :mod:`stereoloc_gym.sources.log_maps`): ``"stereo"``, the log's own stereo depth
    (matched and pruned like the env's observations) back-projected with the
    ground-truth poses, up to ``max_range_m`` from the camera: a *self-map*, made
    from the very frames the episode replays; ``"stereo_other_frames"``, the same
    from the frames of the clip the episode does *not* replay (``log.frame_step >=
    2``; with 2, frame phase 1: map from the even frames, localize on the odd ones):
    the map no longer holds the localized frames' own matching errors, but it is
    still the same drive a tenth of a second apart (a lower bar of a separate
    survey); ``"lidar"``, the log's lidar scans accumulated with the ground-truth
    poses, up to ``max_range_m`` from the lidar. ``mapping_stride`` and
    ``mapping_min_views`` count the frames a stereo map is made from.
    """

    kind: Literal["mesh", "points", "file", "stereo", "stereo_other_frames", "lidar"] = "mesh"
    file: str = ""
    offset_m: tuple[float, float, float] = num((0.0, 0.0, 0.0))
    points_per_m2: float = num(20.0, gt=0)
    noise_m: float = num(0.02, ge=0)
    max_range_m: float = num(40.0, gt=0)
    survey_step_m: float = num(4.0, gt=0)
    survey_height_m: float = num(2.3, gt=0)
    survey_up_deg: float = num(25.0, gt=0, lt=80)
    voxel_m: float = num(0.2, gt=0)
    mapping_stride: int = num(1, ge=1)
    mapping_min_views: int = num(1, ge=1)


@dataclass(frozen=True)
class LogConfig:
    """A recorded drive replayed by the episode (``world.kind = "log"``).

    Attributes:
        format: ``"kitti_odometry"`` (a KITTI odometry sequence directory),
            ``"kitti_raw"`` (a KITTI raw drive directory) or ``"native"`` (the
            project's own log format, see :mod:`stereoloc_gym.logs.native`).
        path: the log directory, relative to the scenario file.
        poses_file: ground-truth poses for ``"kitti_odometry"``, relative to the
            scenario file (empty: the reader's default).
        first_frame: first frame of the log used.
        num_frames: frames used from ``first_frame`` on; 0 takes all. The episode
            plays the first ``episode_frames`` of them (more is an error; an
            ``episode_frames`` of 0 plays them all).
        gnss: ``"recorded"`` replays the log's own GNSS readings (the outage script
            still applies on top); ``"simulate"`` draws them from the ground truth
            with the ``[gnss]`` receiver model (also when the log has none).
        frame_step: the episode replays every ``frame_step``-th frame of the clip,
            starting at ``frame_phase`` (``0 <= frame_phase < frame_step``). The
            scenario's ``rate_hz`` is the episode's rate: the log's own frames are
            timed at ``rate_hz * frame_step`` when it has no timestamps. The frames
            left out are what a ``map.kind = "stereo_other_frames"`` map is built from.
        frame_phase: the first replayed frame of the clip (see ``frame_step``).
    """

    format: Literal["kitti_odometry", "kitti_raw", "native"] = "native"
    path: str = ""
    poses_file: str = ""
    first_frame: int = num(0, ge=0)
    num_frames: int = num(0, ge=0)
    gnss: Literal["recorded", "simulate"] = "recorded"
    frame_step: int = num(1, ge=1)
    frame_phase: int = num(0, ge=0)


@dataclass(frozen=True)
class RouteConfig:
    """Route over the street graph and its speed profile.

    The route is drawn per episode from ``seed`` and the episode seed (``seed = 0``,
    the default: from the episode seed alone). Up to 0.2.0 ``seed`` was read by
    nothing: results computed then drew every route from the episode seed alone, and
    the bench keys them apart (:data:`stereoloc_gym.bench.content.ROUTE_SEED_DRAWN`).
    Worlds loaded from a mesh file have no street graph: they need ``waypoints_xy``
    (metres, world frame), which the route then follows at ``ground_z_m``. City models
    follow ``waypoints_xy`` where given (else the route derived from their road
    surfaces) at the height of their ground, not ``ground_z_m``.

    ``through_zone`` names a world zone (e.g. ``"tunnel"``) that the route must drive
    through: it then starts ``lead_in_m`` metres (along the street) before the zone's
    entrance, in the right-hand lane of the street the zone covers, heading into the
    zone, drives straight through the whole zone and its street, and only then goes
    on with the usual random walk. Which end it enters from is drawn per episode.
    Empty (the default): the start is a random point of a random street.
    """

    seed: int = num(0, ge=0)
    length_m: float = num(1000.0, gt=0)
    cruise_speed_mps: float = num(10.0, gt=0)
    turn_speed_mps: float = num(5.0, gt=0)
    max_accel_mps2: float = num(1.5, gt=0)
    turn_probability: float = num(0.5, ge=0, le=1)
    lane_offset_m: float = num(1.8, ge=0)
    pitch_amplitude_deg: float = num(0.4, ge=0, lt=90)
    roll_amplitude_deg: float = num(0.4, ge=0, lt=90)
    waypoints_xy: tuple[tuple[float, float], ...] = num(())
    ground_z_m: float = num(0.0)
    through_zone: str = ""
    lead_in_m: float = num(40.0, ge=0)


@dataclass(frozen=True)
class RigConfig:
    """Stereo rig.

    ``preset`` fills intrinsics and resolution: ``"default"`` (640x192, fx 358 px,
    baseline 0.54 m: half a KITTI camera, fast) or ``"kitti"`` (1242x375, fx 721 px,
    baseline 0.54 m). Any explicit non-zero value overrides the preset.
    ``vehicle_T_camera`` is ``[x, y, z, roll, pitch, yaw]`` (m, deg) of the left
    camera's *vehicle-aligned* frame (x forward, y left, z up) in the vehicle frame;
    the optical OpenCV frame is derived from it. The vehicle origin is the GNSS
    antenna, 1.7 m above the ground, so the default puts the cameras 1.6 m up and
    1 m ahead of the antenna.

    The *tracker* may use another ``vehicle_T_camera`` than the sensors (what a
    calibration error costs the tracker): ``tracker_vehicle_T_camera``
    (``[x, y, z, roll, pitch, yaw]``, m and deg, same convention) or
    ``calibration_file`` (a JSON file written by ``stereoloc calibrate``; a relative
    path is relative to the scenario file, like ``world.mesh_file``). At most one of
    the two; neither (the default): the tracker's cost uses the true transform. The
    sensors always use ``vehicle_T_camera``.
    """

    preset: Literal["default", "kitti"] = "default"
    width: int = num(0, ge=0)
    height: int = num(0, ge=0)
    fx: float = num(0.0, ge=0)
    fy: float = num(0.0, ge=0)
    cx: float = num(0.0, ge=0)
    cy: float = num(0.0, ge=0)
    baseline_m: float = num(0.0, ge=0)
    vehicle_T_camera: tuple[float, float, float, float, float, float] = num(
        (1.0, 0.0, -0.1, 0.0, 0.0, 0.0)
    )
    max_depth_m: float = num(80.0, gt=0)
    tracker_vehicle_T_camera: tuple[float, ...] = num(())
    calibration_file: str = ""


@dataclass(frozen=True)
class StereoConfig:
    """How the observed depth is made.

    Attributes:
        mode: ``"sgbm"`` (OpenCV StereoSGBM on the rendered pair) or
            ``"noise_model"`` (rendered depth + disparity-domain noise and dropout).
        num_disparities: SGBM search range in pixels (multiple of 16).
        block_size: SGBM block size (odd).
        noise_px: disparity noise 1-sigma for ``"noise_model"``.
        dropout: share of pixels dropped for ``"noise_model"``.
        prune: apply v-disparity pruning to build the cost mask.
    """

    mode: Literal["sgbm", "noise_model"] = "sgbm"
    num_disparities: int = num(64, ge=16)
    block_size: int = num(5, ge=1)
    noise_px: float = num(0.25, ge=0)
    dropout: float = num(0.15, ge=0, lt=1)
    prune: bool = True


@dataclass(frozen=True)
class GnssConfig:
    """GNSS-INS receiver model (metres, degrees, seconds).

    The defaults are a good dual-antenna GNSS-INS of a test vehicle in a mid-rise
    street (the seed paper bootstraps its tracker from such a unit): 0.15 m white
    noise and a 0.3 m slowly drifting bias in open sky, both scaled by
    ``1 + canyon_gain * (1 - sky_openness)`` where buildings block the sky
    (about 1.5x in ``urban_grid``). ``urban_canyon`` has an automotive receiver
    (1.3 m in open sky) degraded about 2x by its towers, to about 2.8 m.

    Attributes:
        rate_hz: fix rate; between fixes the reading holds the last fix.
        sigma_m, vertical_sigma_m: white noise 1-sigma, horizontal / vertical.
        bias_sigma_m, bias_tau_s: stationary 1-sigma and time constant of the
            first-order Gauss-Markov bias (per axis).
        canyon_gain: growth of noise and bias with the blocked share of the sky.
        attitude_sigma_deg, heading_sigma_deg: INS roll/pitch and yaw noise.
    """

    rate_hz: float = num(10.0, gt=0)
    sigma_m: float = num(0.15, ge=0)
    vertical_sigma_m: float = num(0.3, ge=0)
    bias_sigma_m: float = num(0.3, ge=0)
    bias_tau_s: float = num(60.0, gt=0)
    canyon_gain: float = num(1.0, ge=0)
    attitude_sigma_deg: float = num(0.2, ge=0)
    heading_sigma_deg: float = num(0.5, ge=0)


@dataclass(frozen=True)
class OutageConfig:
    """GNSS outage script; the union of all three kinds is applied.

    Attributes:
        intervals_s: ``[[t0, t1], ...]`` seconds from episode start (half-open).
        periodic_on_frames, periodic_off_frames: the paper's pattern, b frames with
            GNSS then k without, repeating from ``periodic_start_frame``; 0 disables.
        zones: names of world zones (e.g. ``"tunnel"``) where GNSS is lost.
    """

    intervals_s: tuple[tuple[float, float], ...] = num((), ge=0)
    periodic_on_frames: int = num(0, ge=0)
    periodic_off_frames: int = num(0, ge=0)
    periodic_start_frame: int = num(0, ge=0)
    zones: tuple[str, ...] = ()


@dataclass(frozen=True)
class OdometryConfig:
    """Wheel speed and yaw-rate sensor model."""

    speed_sigma_mps: float = num(0.05, ge=0)
    speed_scale_bias: float = num(0.01, gt=-1)
    yaw_rate_sigma_dps: float = num(0.2, ge=0)
    yaw_rate_bias_dps: float = num(0.05)


@dataclass(frozen=True)
class ClutterConfig:
    """Dynamic objects seen by the cameras but absent from the map."""

    seed: int = num(0, ge=0)
    moving_cars: int = num(0, ge=0)
    pedestrians: int = num(0, ge=0)
    max_distance_m: float = num(60.0, gt=0)


@dataclass(frozen=True)
class CostConfig:
    """The depth cost trackers minimise (see :mod:`stereoloc_gym.localization.cost`).

    Attributes:
        downsample: the virtual depth is rendered at ``1/downsample`` of the rig
            resolution; the stereo disparity is pooled to the same grid.
        truncation_px: disparity residuals are truncated at this many pixels
            (full-resolution pixels).
        min_depth_m: pixels nearer than this are ignored.
        comparison: ``"disparity"`` (residuals in disparity pixels, the default) or
            ``"depth"`` (residuals in metres, truncated at ``truncation_m``), kept to
            measure one against the other.
        truncation_m: truncation of the ``"depth"`` comparison.
        sample_cells: the cost is evaluated at most at this many used cells of the
            grid (stride-subsampled in raster order); 0 uses every used cell.
        backend: virtual depth backend: ``"pyrender"`` (the reference: renders the
            grid) or ``"fast"`` (Embree ray casting or point splats at the sampled
            cells only). The default is ``"pyrender"``, except in scenarios with
            ``world.kind = "log"``, where it is ``"fast"``
            (:data:`stereoloc_gym.config.loading.KIND_DEFAULTS`).
        point_size_px: splat size of point maps in the virtual depth, cost-grid
            pixels (the nearest splat wins, so big splats pull the virtual depth of
            receding surfaces such as the road towards the camera: on urban_grid's
            survey about 3.5 % at 3 px and 0.2 % at 1 px; keep it near the survey's
            point spacing on the grid).
    """

    downsample: int = num(4, ge=1)
    truncation_px: float = num(2.0, gt=0)
    min_depth_m: float = num(1.0, gt=0)
    comparison: Literal["disparity", "depth"] = "disparity"
    truncation_m: float = num(2.0, gt=0)
    sample_cells: int = num(1024, ge=0)
    backend: Literal["pyrender", "fast"] = "pyrender"
    point_size_px: float = num(3.0, gt=0)


@dataclass(frozen=True)
class TrackerConfig:
    """The tracking loop of ``StereoLocTrack-v0`` and ``stereoloc episode`` (see
    :mod:`stereoloc_gym.tracking`).

    The per-frame search box is derived from the largest plausible motion between two
    frames (``dt = 1 / rate_hz``): translation half-widths ``max_speed_mps * dt``
    forward and ``max(lateral_fraction * forward, min_lateral_m)`` laterally and
    vertically; rotation half-widths ``max_yaw_rate_dps * dt`` in yaw and
    ``max_roll_pitch_deg`` in roll and pitch. The task's box is these half-widths times
    the optimizer's ``box_scale`` (and the Track env's action scale).

    Optimizer parameters are not part of the schema (TOML tables of arbitrary keys do
    not fit it): pass them at call time, ``gymnasium.make(...,
    optimizer_params={"inertia": 0.2})``.

    Attributes:
        optimizer: registry name of the optimizer (``stereoloc_gym.optimizers.available()``).
        budget: cost evaluations per tracked frame.
        prediction: the ``"predicted"`` anchor (MPML's second swarm):
            ``"odometry"`` (default), the previous estimate moved by the frame's wheel
            odometry, or ``"constant_velocity"``, the seed paper's
            ``x(t-1) + (x(t-1) - x(t-2))`` from the last two estimates. Measured on
            urban_grid (SGBM, 30 depth-only frames, seed 0): MPML with the
            constant-velocity anchor diverges past 10 m within 20 frames, because one
            jittery estimate along the weakly observed street axis doubles into the
            next prediction; with the odometry anchor it tracks (0.42 m mean).
        bootstrap_frames: ``b``, frames of GNSS-INS fed to the Kalman filter before
            the tracker is (re)initialised from it.
        reinit_on_gnss_return: re-bootstrap for ``b`` frames each time GNSS returns
            after an outage (the paper's protocol); False tracks with depth only after
            the first bootstrap.
        max_speed_mps, max_yaw_rate_dps: the largest motion the box must contain.
        lateral_fraction, min_lateral_m: lateral/vertical half-width, as a fraction of
            the forward one, and its floor in metres.
        max_roll_pitch_deg: roll and pitch half-width, degrees.
        motion_sigma_fraction: process-noise 1-sigma handed to particle filters, as a
            fraction of the nominal half-widths.
        kalman_accel_sigma_mps2: white-acceleration 1-sigma of the Kalman filter.
        kalman_yaw_accel_sigma_dps2: white yaw-acceleration 1-sigma, deg/s^2.
        kalman_heading_sigma_deg: 1-sigma assumed for the INS heading reading.
        kalman_use_odometry: also feed wheel speed and yaw rate (with a zero-lateral-
            velocity constraint) to the Kalman filter.
    """

    optimizer: str = "mpml"
    budget: int = num(250, ge=1)
    prediction: Literal["constant_velocity", "odometry"] = "odometry"
    bootstrap_frames: int = num(5, ge=1)
    reinit_on_gnss_return: bool = True
    max_speed_mps: float = num(20.0, gt=0)
    max_yaw_rate_dps: float = num(30.0, gt=0)
    lateral_fraction: float = num(0.3, ge=0)
    min_lateral_m: float = num(0.3, ge=0)
    max_roll_pitch_deg: float = num(1.0, gt=0)
    motion_sigma_fraction: float = num(0.1, ge=0)
    kalman_accel_sigma_mps2: float = num(1.0, gt=0)
    kalman_yaw_accel_sigma_dps2: float = num(20.0, gt=0)
    kalman_heading_sigma_deg: float = num(1.0, gt=0)
    kalman_use_odometry: bool = True


@dataclass(frozen=True)
class Scenario:
    """One scenario: what a world, a trajectory, a rig and sensors are made from."""

    name: str
    description: str = ""
    rate_hz: float = num(10.0, gt=0)
    episode_frames: int = num(600, ge=0)
    divergence_m: float = num(10.0, gt=0)
    world: WorldConfig = field(default_factory=WorldConfig)
    map: MapConfig = field(default_factory=MapConfig)
    route: RouteConfig = field(default_factory=RouteConfig)
    rig: RigConfig = field(default_factory=RigConfig)
    stereo: StereoConfig = field(default_factory=StereoConfig)
    gnss: GnssConfig = field(default_factory=GnssConfig)
    outages: OutageConfig = field(default_factory=OutageConfig)
    odometry: OdometryConfig = field(default_factory=OdometryConfig)
    clutter: ClutterConfig = field(default_factory=ClutterConfig)
    cost: CostConfig = field(default_factory=CostConfig)
    tracker: TrackerConfig = field(default_factory=TrackerConfig)
    log: LogConfig = field(default_factory=LogConfig)
    source_file: str = ""
