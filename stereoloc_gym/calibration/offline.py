"""The off-line phase: estimating the fixed ``vehicle_T_camera`` by optimization.

The seed paper does not measure the vehicle-to-stereo transform: it estimates it
off-line from a training set of stereo depth maps whose ``world_T_vehicle`` comes from
GNSS-INS in open sky, by minimising the depth cost summed over the set.

**Task** (:func:`make_calibration_task`). One episode of a scenario is drawn from the
seed; its training frames are ``frames`` GNSS-valid frames whose sky openness is at
least ``min_sky_openness`` (open sky), at least ``min_spacing_frames`` apart, drawn
with a Generator derived from the seed. Each frame's observed depth goes through the
scenario's stereo pipeline (SGBM or the noise model, pruned or not), and its pose is
the GNSS-INS reading as the sensors give it (noisy), never the truth.

**Parametrisation.** 6-dim ``X = [dx, dy, dz, droll, dpitch, dyaw]`` (m, rad): an
additive offset of the ``[x, y, z, roll, pitch, yaw]`` of the left camera's
vehicle-aligned frame (x forward, y left, z up; the rig's convention, see
:class:`~stereoloc_gym.config.schema.RigConfig`) from a rough hand-measured *guess*; the
search box is ``+-limits``. The optical ``vehicle_T_camera`` is derived from it
(``aligned @ ALIGNED_T_OPTICAL``).

**Objective.** ``J(C) = sum_k cost_k(W_k @ C @ inv(C_rig))``: each training frame's
:class:`~stereoloc_gym.localization.problem.LocalizationProblem` renders at ``world_T_vehicle @
rig.vehicle_T_camera``, so a candidate camera ``C`` for the frame of GNSS-INS pose
``W_k`` is scored by passing ``W_k @ C @ inv(rig.vehicle_T_camera)``. One candidate
costs one evaluation, whatever the number of frames.

**Errors** (:class:`CalibrationResult`): of the estimated optical ``vehicle_T_camera``
against the true one: translation (mm), rotation angle (deg) and the paper's 7-dim
feature-space distance (:mod:`stereoloc_gym.core.metrics`), computed on the optical
transform, whose rotation (about 120 deg) keeps the axis-angle vector well defined.
"""

from __future__ import annotations

import dataclasses
import json
import time
from collections.abc import Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import ArrayLike, NDArray

from stereoloc_gym.config.loading import load_scenario
from stereoloc_gym.config.schema import Scenario
from stereoloc_gym.core.geometry import invert, matrix_to_xyzrpy, xyzrpy_to_matrix
from stereoloc_gym.core.metrics import step_errors
from stereoloc_gym.core.rig import (
    ALIGNED_T_OPTICAL,
    CALIBRATION_FORMAT,
    CALIBRATION_KEY,
    CALIBRATION_MATRIX_KEY,
    StereoRig,
    read_calibration_file,
)
from stereoloc_gym.errors import StereoLocError
from stereoloc_gym.localization.cost import CostError
from stereoloc_gym.localization.problem import LocalizationProblem, make_problem
from stereoloc_gym.optimizers import FrameTask, Optimizer, checked_solve, make_optimizer
from stereoloc_gym.render.renderer import MapRenderer
from stereoloc_gym.sensing.pipeline import StereoPipeline
from stereoloc_gym.sources.synthetic import SyntheticSource
from stereoloc_gym.tracking.task import offset_task

FloatArray = NDArray[np.float64]

#: Dimension of the search space ``[dx, dy, dz, droll, dpitch, dyaw]`` (m, rad).
CALIB_DIM = 6
#: Default search half-widths: metres for x, y, z, degrees for roll, pitch, yaw.
DEFAULT_LIMITS = (0.2, 0.2, 0.2, 2.0, 2.0, 2.0)
#: Default error of the hand-measured guess (uniform per axis): m and deg.
DEFAULT_GUESS_ERROR = (0.1, 0.1, 0.1, 1.0, 1.0, 1.0)
#: Default optimizer budget: 5 particles x 100 iterations (the seed paper's PSO).
DEFAULT_BUDGET = 500


class CalibrationError(StereoLocError, ValueError):
    """A calibration task cannot be built (e.g. too few open-sky frames)."""


def _mdeg_to_mrad(v: ArrayLike, what: str) -> FloatArray:
    a = np.asarray(v, dtype=np.float64)
    if a.shape != (6,) or not np.isfinite(a).all():
        raise CalibrationError(
            f"{what} must be 6 finite numbers (x, y, z m; roll, pitch, yaw deg), got {v!r}"
        )
    return np.concatenate([a[:3], np.radians(a[3:])])


def aligned_to_camera(xyzrpy: ArrayLike) -> FloatArray:
    """Optical ``vehicle_T_camera`` of vehicle-aligned camera poses.

    Args:
        xyzrpy: ``(6,)`` or ``(N, 6)`` ``[x, y, z, roll, pitch, yaw]`` (m, rad) of the
            camera's vehicle-aligned frame in the vehicle frame.

    Returns:
        ``(4, 4)`` or ``(N, 4, 4)`` ``vehicle_T_camera`` (OpenCV optical camera frame).
    """
    return xyzrpy_to_matrix(xyzrpy) @ ALIGNED_T_OPTICAL


def camera_to_aligned(vehicle_T_camera: ArrayLike) -> FloatArray:
    """``[x, y, z, roll, pitch, yaw]`` (m, rad) of an optical ``(4, 4)`` ``vehicle_T_camera``."""
    T = np.asarray(vehicle_T_camera, dtype=np.float64)
    return matrix_to_xyzrpy(T @ invert(ALIGNED_T_OPTICAL))


@dataclass(frozen=True)
class CalibrationFrame:
    """One training frame.

    Attributes:
        frame: frame index in the training episode.
        world_T_vehicle: ``(4, 4)`` GNSS-INS pose of the frame (what the objective uses).
        world_T_vehicle_true: ``(4, 4)`` true pose (diagnostics only; never used by
            the objective).
        sky_openness: open-sky fraction at the frame, in ``[0, 1]``.
        problem: the frame's localization problem (observed depth, cost).
    """

    frame: int
    world_T_vehicle: FloatArray
    world_T_vehicle_true: FloatArray
    sky_openness: float
    problem: LocalizationProblem = field(repr=False)


@dataclass
class CalibrationTask:
    """Estimate ``vehicle_T_camera`` from a training set (see the module docstring).

    Attributes:
        scenario: scenario name.
        seed: seed the training set was drawn from.
        frames: the training frames.
        rig: the sensors' rig; ``rig.vehicle_T_camera`` is the truth (scoring only).
        guess: ``(6,)`` hand-measured ``[x, y, z, roll, pitch, yaw]`` (m, rad).
        limits: ``(6,)`` search half-widths around the guess (m, rad).
        prune: whether the observed depth was pruned (v-disparity).
        backend: virtual depth backend of the cost (``"fast"`` or ``"pyrender"``).
    """

    scenario: str
    seed: int
    frames: tuple[CalibrationFrame, ...]
    rig: StereoRig
    guess: FloatArray
    limits: FloatArray
    prune: bool
    backend: str
    _renderer: MapRenderer | None = field(default=None, repr=False)

    @property
    def low(self) -> FloatArray:
        """``(6,)`` lower corner of the search box (offsets from the guess, m and rad)."""
        return -np.asarray(self.limits, dtype=np.float64)

    @property
    def high(self) -> FloatArray:
        """``(6,)`` upper corner of the search box (m, rad)."""
        return np.asarray(self.limits, dtype=np.float64).copy()

    @property
    def true_xyzrpy(self) -> FloatArray:
        """``(6,)`` the true aligned camera pose (m, rad); for scoring only."""
        return camera_to_aligned(self.rig.vehicle_T_camera)

    def vehicle_T_camera(self, X: ArrayLike) -> FloatArray:
        """``(N, 4, 4)`` candidate ``vehicle_T_camera`` of offsets ``X`` ``(N, 6)`` (m, rad)."""
        X = np.asarray(X, dtype=np.float64).reshape(-1, CALIB_DIM)
        return aligned_to_camera(self.guess[None, :] + X)

    def total_cost(self, vehicle_T_camera: ArrayLike) -> FloatArray:
        """Summed depth cost of candidate transforms over the training frames.

        Args:
            vehicle_T_camera: ``(N, 4, 4)`` (or ``(4, 4)``) candidate transforms.

        Returns:
            ``(N,) float64`` sum over frames of the per-frame cost (pixels).
        """
        C = np.asarray(vehicle_T_camera, dtype=np.float64)
        if C.ndim == 2:
            C = C[None]
        right = C @ invert(self.rig.vehicle_T_camera)
        total = np.zeros(len(C))
        for f in self.frames:
            total += f.problem.cost(f.world_T_vehicle[None] @ right)
        return total

    def objective(self, X: ArrayLike) -> FloatArray:
        """``(N,)`` summed cost of offsets ``X`` ``(N, 6)`` from the guess (m, rad)."""
        return self.total_cost(self.vehicle_T_camera(X))

    def frame_task(self, budget: int) -> FrameTask:
        """The optimizer's view: the objective over offsets from the guess in
        ``+-limits``, with the guess as both anchors (``"previous"``, ``"predicted"``)."""
        return offset_task(self.objective, self.limits, budget, frame=0, reinitialized=True)

    def close(self) -> None:
        """Release the map renderer."""
        if self._renderer is not None:
            self._renderer.close()
            self._renderer = None


def select_training_frames(
    gnss_valid: ArrayLike,
    sky_openness: ArrayLike,
    n: int,
    rng: np.random.Generator,
    *,
    min_sky_openness: float,
    min_spacing_frames: int,
) -> NDArray[np.int64]:
    """Draw ``n`` open-sky, GNSS-valid frames at least ``min_spacing_frames`` apart.

    Eligible frames are visited in a random order (``rng.permutation``) and taken
    greedily when far enough from every frame already taken.

    Args:
        gnss_valid: ``(T,) bool`` GNSS validity per frame.
        sky_openness: ``(T,)`` open-sky fraction per frame.
        n: frames wanted.
        rng: the draw's generator.
        min_sky_openness: frames below this openness are not open sky.
        min_spacing_frames: minimum index distance between two chosen frames.

    Returns:
        ``(n,) int64`` sorted frame indices.

    Raises:
        CalibrationError: fewer than ``n`` frames qualify (the message says how many).
    """
    valid = np.asarray(gnss_valid, dtype=bool)
    sky = np.asarray(sky_openness, dtype=np.float64)
    eligible = np.flatnonzero(valid & (sky >= min_sky_openness))
    chosen: list[int] = []
    for k in rng.permutation(eligible):
        if all(abs(int(k) - c) >= min_spacing_frames for c in chosen):
            chosen.append(int(k))
            if len(chosen) == n:
                break
    if len(chosen) < n:
        raise CalibrationError(
            f"only {len(chosen)} training frames qualify ({len(eligible)} GNSS-valid frames "
            f"with sky openness >= {min_sky_openness}, spaced >= {min_spacing_frames} "
            f"frames); {n} asked. Lower min_sky_openness / min_spacing_frames or "
            "lengthen the episode"
        )
    return np.array(sorted(chosen), dtype=np.int64)


def make_calibration_task(
    scenario: str | Scenario,
    seed: int,
    *,
    frames: int = 15,
    prune: bool = True,
    guess: Sequence[float] | None = None,
    guess_error: Sequence[float] = DEFAULT_GUESS_ERROR,
    limits: Sequence[float] = DEFAULT_LIMITS,
    min_sky_openness: float = 0.6,
    min_spacing_frames: int = 5,
    backend: str = "fast",
    **overrides: Any,
) -> CalibrationTask:
    """Draw a calibration training set from one episode of a scenario.

    Args:
        scenario: scenario name, path or loaded :class:`Scenario`.
        seed: seeds the episode, the frame draw and the guess (independent children).
        frames: training frames (the paper: 15).
        prune: v-disparity pruning of the observed depth (sets ``stereo.prune``).
        guess: hand-measured ``[x, y, z, roll, pitch, yaw]`` (m, deg); ``None``: the
            truth plus a uniform error within ``+-guess_error``, drawn from the seed.
        guess_error: per-axis half-width (m, deg) of that drawn error.
        limits: search half-widths around the guess (m, deg).
        min_sky_openness: open-sky threshold of a training frame.
        min_spacing_frames: minimum distance between training frames.
        backend: the cost's virtual depth backend (``"fast"``: ray casting).
        **overrides: scenario overrides (``stereo__mode="noise_model"``).

    Returns:
        The task (call :meth:`CalibrationTask.close` when done).

    Raises:
        CalibrationError: bad arguments or too few qualifying frames.
        CostError: a training frame without any valid stereo depth (names the frame).
    """
    if int(frames) < 1:
        raise CalibrationError(f"frames must be >= 1, got {frames!r}")
    lim = _mdeg_to_mrad(limits, "limits")
    if (lim <= 0).any():
        raise CalibrationError(f"limits must be > 0 on every axis, got {list(limits)}")
    if backend not in ("fast", "pyrender"):
        raise CalibrationError(f"unknown backend {backend!r}; expected 'fast' or 'pyrender'")
    if isinstance(scenario, Scenario):
        if overrides:
            raise CalibrationError("overrides need a scenario name or path, not a Scenario")
        scn = scenario
    else:
        scn = load_scenario(scenario, **overrides)
    scn = dataclasses.replace(scn, stereo=dataclasses.replace(scn.stereo, prune=bool(prune)))
    r_episode, r_frames, r_guess = np.random.default_rng(int(seed)).spawn(3)
    source = SyntheticSource(scn)
    renderer: MapRenderer | None = None
    try:
        source.reset(r_episode)
        xy = source.trajectory.world_T_vehicle[:, :2, 3]
        sky = np.asarray(source.world.sky_openness(xy), dtype=np.float64)
        idx = select_training_frames(
            source.gnss_valid(), sky, int(frames), r_frames,
            min_sky_openness=min_sky_openness, min_spacing_frames=int(min_spacing_frames),
        )  # fmt: skip
        rig = source.rig
        truth = camera_to_aligned(rig.vehicle_T_camera)
        if guess is None:
            err = _mdeg_to_mrad(guess_error, "guess_error")
            g = truth + r_guess.uniform(-err, err)
        else:
            g = _mdeg_to_mrad(guess, "guess")
        renderer = MapRenderer(source.map_model, rig, scn.cost.downsample)
        caster = None
        if backend == "fast":
            from stereoloc_gym.fast.raycast import RayCaster

            # one scene of the whole map: the training frames lie far apart, and a tiled
            # window would be rebuilt at every frame switch (the result is the same)
            caster = RayCaster(source.map_model, renderer.small_rig, tile_m=None)
        pipeline = StereoPipeline(scn.stereo, rig)
        out: list[CalibrationFrame] = []
        for k in idx:
            fr = source.frame(int(k))
            problem = make_problem(
                fr, pipeline.process(fr), renderer, rig, scn.cost, dt_s=1.0 / source.rate_hz,
                backend=backend,
                caster_factory=(lambda c=caster: c) if caster is not None else None,
            )  # fmt: skip
            if len(problem.cells) == 0:
                raise CostError(f"training frame {int(k)}: no valid stereo depth in the cost grid")
            W = problem.prior.gnss_world_T_vehicle
            out.append(CalibrationFrame(int(k), W, fr.world_T_vehicle_true, float(sky[k]), problem))
    finally:
        source.close()
    return CalibrationTask(
        scenario=scn.name,
        seed=int(seed),
        frames=tuple(out),
        rig=rig,
        guess=g,
        limits=lim,
        prune=bool(prune),
        backend=backend,
        _renderer=renderer,
    )


@dataclass(frozen=True)
class CalibrationResult:
    """An estimated ``vehicle_T_camera`` and its errors against the truth.

    Attributes:
        optimizer: registry name.
        seed: the optimizer's seed (trial).
        budget: evaluations allowed; ``evaluations``: spent.
        wall_time_s: wall time of the search, seconds.
        cost: summed cost of the estimate (pixels); ``true_cost``: of the true transform.
        estimate_xyzrpy: ``(6,)`` estimated aligned camera pose (m, deg).
        vehicle_T_camera: ``(4, 4)`` estimated optical ``vehicle_T_camera``.
        feature_space: the paper's 7-dim feature-space error of the estimate.
        translation_mm, rotation_deg: translation and rotation errors.
        guess_translation_mm, guess_rotation_deg: the same for the guess.
    """

    optimizer: str
    seed: int
    budget: int
    evaluations: int
    wall_time_s: float
    cost: float
    true_cost: float
    estimate_xyzrpy: FloatArray
    vehicle_T_camera: FloatArray
    feature_space: float
    translation_mm: float
    rotation_deg: float
    guess_translation_mm: float
    guess_rotation_deg: float

    def to_json_dict(self) -> dict[str, Any]:
        """JSON-friendly dict (arrays as lists)."""
        return {
            "optimizer": self.optimizer,
            "seed": self.seed,
            "budget": self.budget,
            "evaluations": self.evaluations,
            "wall_time_s": float(self.wall_time_s),
            "cost": float(self.cost),
            "true_cost": float(self.true_cost),
            CALIBRATION_KEY: [float(v) for v in self.estimate_xyzrpy],
            CALIBRATION_MATRIX_KEY: np.asarray(self.vehicle_T_camera).tolist(),
            "feature_space": float(self.feature_space),
            "translation_mm": float(self.translation_mm),
            "rotation_deg": float(self.rotation_deg),
            "guess_translation_mm": float(self.guess_translation_mm),
            "guess_rotation_deg": float(self.guess_rotation_deg),
        }


def transform_errors(estimate: ArrayLike, truth: ArrayLike) -> tuple[float, float, float]:
    """``(feature_space, translation_mm, rotation_deg)`` of a ``(4, 4)`` estimate."""
    e = step_errors(np.asarray(estimate, float), np.asarray(truth, float))
    return float(e.feature_space), 1e3 * float(e.translation_m), float(e.rotation_deg)


def calibrate(
    task: CalibrationTask,
    optimizer: str | Optimizer,
    budget: int = DEFAULT_BUDGET,
    seed: int = 0,
    *,
    optimizer_params: dict[str, Any] | None = None,
) -> CalibrationResult:
    """Solve a calibration task with a registered optimizer.

    The optimizer runs through :func:`~stereoloc_gym.optimizers.checked_solve`, so the budget, the
    box and finiteness are enforced and errors name the optimizer.

    Args:
        task: the calibration task.
        optimizer: a registry name (built with ``np.random.default_rng(seed)``) or an
            optimizer instance (then ``seed`` and ``optimizer_params`` are not used).
        budget: evaluations of the summed objective (one per candidate).
        seed: the trial's seed.
        optimizer_params: parameters of a named optimizer.

    Returns:
        The :class:`CalibrationResult`.

    Raises:
        OptimizerError: the optimizer misbehaved (over budget, NaN, out of the box).
    """
    if isinstance(optimizer, str):
        rng = np.random.default_rng(int(seed))
        opt = make_optimizer(optimizer, rng, **(optimizer_params or {}))
    else:
        opt = optimizer
    t0 = time.perf_counter()
    res = checked_solve(opt, task.frame_task(budget))
    wall = time.perf_counter() - t0
    est = task.vehicle_T_camera(res.x)[0]
    truth = task.rig.vehicle_T_camera
    fs, tmm, rdeg = transform_errors(est, truth)
    _, gmm, gdeg = transform_errors(aligned_to_camera(task.guess), truth)
    xyz_rpy = camera_to_aligned(est)
    return CalibrationResult(
        optimizer=opt.name,
        seed=int(seed),
        budget=int(budget),
        evaluations=int(res.evaluations),
        wall_time_s=wall,
        cost=float(res.cost),
        true_cost=float(task.total_cost(truth)[0]),
        estimate_xyzrpy=np.concatenate([xyz_rpy[:3], np.degrees(xyz_rpy[3:])]),
        vehicle_T_camera=est,
        feature_space=fs,
        translation_mm=tmm,
        rotation_deg=rdeg,
        guess_translation_mm=gmm,
        guess_rotation_deg=gdeg,
    )


def calibrate_scenario(
    scenario: str | Scenario,
    optimizer: str,
    *,
    budget: int = DEFAULT_BUDGET,
    seed: int = 0,
    training_seed: int = 0,
    optimizer_params: dict[str, Any] | None = None,
    **task_kwargs: Any,
) -> tuple[CalibrationResult, CalibrationTask]:
    """Build a task, calibrate it and release its renderer (the CLI's and the bench's call).

    Args:
        scenario: scenario name, path or :class:`Scenario`.
        optimizer: registry name.
        budget: evaluations of the summed objective.
        seed: the optimizer's (trial) seed.
        training_seed: seed of the training set (episode, frames, guess).
        optimizer_params: the optimizer's parameters.
        **task_kwargs: :func:`make_calibration_task` keywords and scenario overrides.

    Returns:
        The result and the (closed) task, whose frames and guess describe the run.
    """
    task = make_calibration_task(scenario, int(training_seed), **task_kwargs)
    try:
        res = calibrate(task, optimizer, budget, seed, optimizer_params=optimizer_params)
    finally:
        task.close()
    return res, task


def write_calibration_file(
    path: str | Path, result: CalibrationResult, task: CalibrationTask | None = None
) -> Path:
    """Write a calibration result as JSON (``rig.calibration_file`` reads it back).

    Keys: ``format`` (``"stereoloc-calibration"``), ``vehicle_T_camera_xyzrpy`` (m,
    deg, the rig config's convention), ``vehicle_T_camera`` (optical ``4x4``), the
    result's errors and counts, and with ``task`` its scenario, seed, training frames,
    guess and limits. The file is read back and checked before returning.

    Returns:
        The path written.
    """
    p = Path(path)
    data: dict[str, Any] = {"format": CALIBRATION_FORMAT, **result.to_json_dict()}
    if task is not None:
        data["task"] = task_json(task)
    p.parent.mkdir(parents=True, exist_ok=True)
    p.write_text(json.dumps(data, indent=2, sort_keys=True) + "\n", encoding="utf-8")
    read_calibration_file(p)
    return p


def task_json(task: CalibrationTask) -> dict[str, Any]:
    """JSON-friendly description of a task (no ground truth): scenario, seed, frames,
    guess and limits in m and deg, pruning and backend."""

    def mdeg(v: FloatArray) -> list[float]:
        return [float(a) for a in np.concatenate([v[:3], np.degrees(v[3:])])]

    return {
        "scenario": task.scenario,
        "seed": task.seed,
        "frames": [f.frame for f in task.frames],
        "guess_xyzrpy": mdeg(task.guess),
        "limits_xyzrpy": mdeg(task.limits),
        "prune": task.prune,
        "backend": task.backend,
    }


__all__ = [
    "CALIB_DIM",
    "DEFAULT_BUDGET",
    "DEFAULT_GUESS_ERROR",
    "DEFAULT_LIMITS",
    "CalibrationError",
    "CalibrationFrame",
    "CalibrationResult",
    "CalibrationTask",
    "aligned_to_camera",
    "calibrate",
    "calibrate_scenario",
    "camera_to_aligned",
    "make_calibration_task",
    "select_training_frames",
    "task_json",
    "transform_errors",
    "write_calibration_file",
]
