"""``imm_ukf``: an IMM over two unscented Kalman filters (Dawood et al.'s fusion).

State of both filters: ``[x, y, yaw]`` (ENU metres, radians; yaw kept unwrapped, so
the IMM's linear mixing of the two filters' states is valid). Process model: the
frame's wheel odometry and gyro (``speed_mps``, ``yaw_rate_rps``) drive a unicycle
along the chord of its arc (:func:`motion_model`, the arc of
:func:`~stereoloc_gym.tracking.task.odometry_delta`), with process noise ``q_pos_m``
and ``q_yaw_deg`` per frame.

Both filters see the same measurement, ``z = [gnss x, y, yaw, vision x, y, yaw]``:
the GNSS-INS fix and the vision pose of :mod:`~stereoloc_gym.trackers.citymodel_vision`
(computed at the odometry prediction). The modes differ in what they believe about
the two sensors, i.e. in their measurement noise ``R``:

* mode 0, **GNSS**: the fix is good (``gnss_sigma_m``: the fix's reported sigma, at
  least ``gnss_sigma_floor_m``, which covers the receiver's bias), the vision pose is
  degraded (``degraded_sigma_m``, ``degraded_yaw_deg``);
* mode 1, **vision**: the vision pose is good (``vision_sigma_m``,
  ``vision_yaw_deg``), the fix is degraded.

A measurement that is absent this frame (GNSS outage, vision fallback) gets an
uninformative block in both modes (``missing_sigma_m``: it is put at the prior mean
with a sigma of 100 m, so it moves neither state nor mode probability). Hence the
mode probability ``p_vision`` is the posterior probability that the vision pose, not
the fix, explains the data: it rises while GNSS is out and vision keeps finding the
map (the GNSS mode then sees only a vision pose it believes degraded), falls back when
a consistent fix returns (the GNSS mode's noise is the smaller one), and rises when
the fix jumps away from a consistent vision pose (multipath). When neither is present
the Markov transition ``[[0.98, 0.02], [0.02, 0.98]]`` pulls it towards 0.5.
Prior mode probabilities ``[0.9, 0.1]`` (GNSS, vision), as in the paper, at every
(re)initialisation from the Kalman state.

Measured on urban_grid (``scripts/citymodel_measure.py``, seeds 0-2, 60 frames, GNSS
out from 1.5 s to 4.5 s): ``p_vision`` is 0.01-0.02 before the outage, 1.00 through
it, 0.03-0.04 after; the error, at the fix's level before (0.47-0.74 m: this world's
GNSS-INS has a 0.3 m bias sigma), falls to 0.04-0.09 m by the outage's end, and is
back at the fix's level after. With GNSS the IMM follows the fix, by design: on this
clean synthetic map the vision pose alone (``citymodel_vision``, 0.01 m) is better
than the fix, the opposite of the paper's streets (1.91 m RMSE), where the GNSS mode
pays.

Elevation, roll and pitch are not in the filters: the output takes them from the vision
pose when there is one, else from the fix, else from the odometry prediction.
"""

from __future__ import annotations

import math
from typing import Any, ClassVar

import numpy as np
from filterpy.kalman import IMMEstimator, MerweScaledSigmaPoints, UnscentedKalmanFilter
from numpy.typing import NDArray

from stereoloc_gym.core.geometry import matrix_to_xyzrpy, xyzrpy_to_matrix
from stereoloc_gym.errors import InvalidValueError
from stereoloc_gym.localization.problem import LocalizationProblem
from stereoloc_gym.trackers.citymodel_vision import DEFAULTS as VISION_DEFAULTS
from stereoloc_gym.trackers.citymodel_vision import FEATURES, vision_pose
from stereoloc_gym.trackers.protocol import TrackerContext, TrackOutput, WholeTracker

FloatArray = NDArray[np.float64]

#: Markov transition matrix of the modes (GNSS, vision), as in the paper.
TRANSITION = np.array([[0.98, 0.02], [0.02, 0.98]])

#: Prior mode probabilities (GNSS, vision), as in the paper.
MODE_PRIOR = np.array([0.9, 0.1])

#: The fusion's own parameters (the vision pipeline's are :data:`VISION_DEFAULTS`).
IMM_DEFAULTS: dict[str, Any] = {
    "gnss_sigma_floor_m": 0.3,
    "gnss_yaw_deg": 1.0,
    "vision_sigma_m": 1.0,
    "vision_yaw_deg": 1.0,
    "degraded_sigma_m": 5.0,
    "degraded_yaw_deg": 5.0,
    "missing_sigma_m": 100.0,
    "q_pos_m": 0.1,
    "q_yaw_deg": 0.3,
    "init_sigma_m": 0.3,
    "init_yaw_deg": 1.0,
}


def motion_model(x: FloatArray, dt: float, speed_mps: float, yaw_rate_rps: float) -> FloatArray:
    """``[x, y, yaw]`` moved along the chord of the odometry arc over ``dt`` seconds."""
    dyaw = yaw_rate_rps * dt
    dist = speed_mps * dt
    heading = x[2] + dyaw / 2.0
    return np.array([x[0] + dist * math.cos(heading), x[1] + dist * math.sin(heading), x[2] + dyaw])


def measurement_model(x: FloatArray) -> FloatArray:
    """``z = h(x)``: the state seen by the fix and by the vision pose (``(6,)``)."""
    return np.concatenate([x, x])


def mode_noise(
    gnss: tuple[float, float] | None, vision_present: bool, params: dict[str, Any]
) -> tuple[FloatArray, FloatArray]:
    """The measurement noise ``R`` (``(6, 6)``) of the GNSS mode and of the vision mode.

    Args:
        gnss: ``(sigma_m, yaw_sigma_deg)`` of the fix (``sigma_m`` raised to
            ``gnss_sigma_floor_m``), ``None`` when there is none.
        vision_present: the vision pipeline gave a pose this frame.
        params: :data:`IMM_DEFAULTS` keys.

    Returns:
        ``(R_gnss_mode, R_vision_mode)`` diagonal matrices (variances, m^2 and rad^2).
    """

    def block(sigma_m: float, yaw_deg: float) -> list[float]:
        return [sigma_m**2, sigma_m**2, math.radians(yaw_deg) ** 2]

    missing = block(params["missing_sigma_m"], 180.0)
    degraded = block(params["degraded_sigma_m"], params["degraded_yaw_deg"])
    good_v = block(params["vision_sigma_m"], params["vision_yaw_deg"])
    if gnss is None:
        g0 = g1 = missing
    else:
        g0 = block(max(gnss[0], params["gnss_sigma_floor_m"]), gnss[1])
        g1 = degraded
    v0, v1 = (degraded, good_v) if vision_present else (missing, missing)
    return np.diag(g0 + v0), np.diag(g1 + v1)


def _unwrap_near(yaw: float, ref: float) -> float:
    return ref + (yaw - ref + math.pi) % (2.0 * math.pi) - math.pi


def check_params(params: dict[str, Any], who: str) -> None:
    """Raise :class:`InvalidValueError` unless every :data:`IMM_DEFAULTS` key of
    ``params`` is a positive finite number (naming ``who`` and the key)."""
    for key in IMM_DEFAULTS:
        v = params[key]
        if isinstance(v, bool) or not isinstance(v, (int, float)) or not math.isfinite(v) or v <= 0:
            raise InvalidValueError(
                f"{who}: parameter {key!r} must be a positive number, got {v!r}"
            )


class ImmFusion:
    """The IMM-UKF fusion itself, without images or map (module docstring).

    Args:
        x0: ``(3,)`` ``[x, y, yaw]`` start state (metres, radians).
        dt_s: nominal frame period, seconds.
        **params: :data:`IMM_DEFAULTS` keys.

    Attributes:
        imm: filterpy's :class:`~filterpy.kalman.IMMEstimator` over the GNSS-mode and
            the vision-mode :class:`~filterpy.kalman.UnscentedKalmanFilter`.
    """

    def __init__(self, x0: FloatArray, dt_s: float, **params: Any) -> None:
        unknown = sorted(set(params) - set(IMM_DEFAULTS))
        if unknown:
            raise InvalidValueError(
                f"ImmFusion: unknown parameters {unknown}; known: {sorted(IMM_DEFAULTS)}"
            )
        p = {**IMM_DEFAULTS, **params}
        check_params(p, "ImmFusion")
        x = np.asarray(x0, dtype=np.float64)
        if x.shape != (3,) or not np.isfinite(x).all():
            raise InvalidValueError(f"ImmFusion: x0 must be a finite (3,) [x, y, yaw], got {x0!r}")
        self.params = p
        self._control = (0.0, 0.0, float(dt_s))
        P0 = np.diag([p["init_sigma_m"] ** 2] * 2 + [math.radians(p["init_yaw_deg"]) ** 2])
        Q = np.diag([p["q_pos_m"] ** 2] * 2 + [math.radians(p["q_yaw_deg"]) ** 2])
        filters = []
        for _ in range(2):
            f = UnscentedKalmanFilter(
                dim_x=3,
                dim_z=6,
                dt=dt_s,
                hx=measurement_model,
                fx=self._fx,
                points=MerweScaledSigmaPoints(3, alpha=0.3, beta=2.0, kappa=0.0),
            )
            f.x = x.copy()
            f.P = P0.copy()
            f.Q = Q.copy()
            filters.append(f)
        self.imm = IMMEstimator(filters, MODE_PRIOR.copy(), TRANSITION.copy())

    def _fx(self, x: FloatArray, dt: float) -> FloatArray:
        # the frame's own dt comes with its odometry (the filters' dt is the nominal one)
        speed, yaw_rate, frame_dt = self._control
        return motion_model(x, frame_dt, speed, yaw_rate)

    @property
    def x(self) -> FloatArray:
        """``(3,)`` the mixed state ``[x, y, yaw]`` (yaw wrapped to ``(-pi, pi]``)."""
        x = self.imm.x.copy()
        x[2] = math.atan2(math.sin(x[2]), math.cos(x[2]))
        return x

    @property
    def mode_probabilities(self) -> FloatArray:
        """``(2,)`` ``[p_gnss, p_vision]``."""
        return self.imm.mu.copy()

    def step(
        self,
        speed_mps: float,
        yaw_rate_rps: float,
        dt_s: float,
        gnss: tuple[FloatArray, float] | None,
        vision: FloatArray | None,
    ) -> FloatArray:
        """One frame: predict with the odometry, update with the fix and the vision pose.

        Args:
            speed_mps, yaw_rate_rps: the frame's odometry.
            dt_s: time since the previous frame, seconds.
            gnss: ``([x, y, yaw], sigma_m)`` of the fix (its sigma is raised to
                ``gnss_sigma_floor_m``), or ``None`` in an outage.
            vision: ``(3,)`` ``[x, y, yaw]`` of the vision pose, or ``None`` on a
                vision fallback.

        Returns:
            ``(2,)`` the mode probabilities ``[p_gnss, p_vision]`` after the update.
        """
        if not (math.isfinite(speed_mps) and math.isfinite(yaw_rate_rps) and dt_s > 0):
            raise InvalidValueError(
                f"ImmFusion.step: odometry must be finite and dt positive, got speed "
                f"{speed_mps}, yaw rate {yaw_rate_rps}, dt {dt_s}"
            )
        self._control = (float(speed_mps), float(yaw_rate_rps), float(dt_s))
        imm = self.imm
        imm.predict()
        ref = float(imm.x[2])
        z = np.concatenate([imm.x, imm.x])
        noise = None
        if gnss is not None:
            g = np.asarray(gnss[0], dtype=np.float64)
            z[:3] = [g[0], g[1], _unwrap_near(float(g[2]), ref)]
            noise = (
                max(float(gnss[1]), self.params["gnss_sigma_floor_m"]),
                self.params["gnss_yaw_deg"],
            )
        if vision is not None:
            v = np.asarray(vision, dtype=np.float64)
            z[3:] = [v[0], v[1], _unwrap_near(float(v[2]), ref)]
        if not np.isfinite(z).all():
            raise InvalidValueError(f"ImmFusion.step: non-finite measurement {z.tolist()}")
        R0, R1 = mode_noise(noise, vision is not None, self.params)
        imm.filters[0].R = R0
        imm.filters[1].R = R1
        imm.update(z)
        return self.mode_probabilities


def _xy_yaw(T: FloatArray) -> FloatArray:
    return matrix_to_xyzrpy(T)[[0, 1, 5]]


class ImmUkfTracker(WholeTracker):
    """``imm_ukf``: IMM of a GNSS-mode and a vision-mode UKF (module docstring).

    Parameters: :data:`IMM_DEFAULTS` and the vision pipeline's :data:`VISION_DEFAULTS`.
    Info per tracked frame: ``mode_probabilities`` ``[p_gnss, p_vision]``,
    ``p_vision``, ``gnss_used``, the vision stage's counts (``vision_ok``,
    ``fallback``, ``pnp_inliers``...).
    """

    name: ClassVar[str] = "imm_ukf"
    requires: ClassVar[frozenset[str]] = frozenset({"images", "virtual_view"})
    defaults: ClassVar[dict[str, Any]] = {**IMM_DEFAULTS, **VISION_DEFAULTS}

    def reset(self, context: TrackerContext) -> None:
        """Check the parameters; keep the intrinsics and the camera mount."""
        check_params(self.params, f"tracker {self.name!r}")
        if self.params["feature"] not in FEATURES:
            raise InvalidValueError(
                f"tracker {self.name!r}: unknown feature {self.params['feature']!r}; "
                f"expected one of {', '.join(FEATURES)}"
            )
        self._K = np.asarray(context.rig.K, dtype=np.float64)
        self._vehicle_T_camera = np.asarray(context.rig.vehicle_T_camera, dtype=np.float64)
        self._vision_params = {k: self.params[k] for k in VISION_DEFAULTS}
        self._imm_params = {k: self.params[k] for k in IMM_DEFAULTS}
        self.fusion: ImmFusion | None = None

    def on_initialize(self, frame: int) -> None:
        """Forget the filters: this tracked frame starts them at the Kalman pose."""
        self.fusion = None

    def track(self, problem: LocalizationProblem, initialize: bool) -> TrackOutput:
        """One tracked frame: predict with odometry, update with the fix and the vision pose."""
        pr = problem.prior
        pred = self.odometry_prediction(problem)
        if self.fusion is None:
            self.fusion = ImmFusion(_xy_yaw(self._history[-1]), pr.dt_s, **self._imm_params)
        T_vis, fix = vision_pose(
            self.context.services, problem.left_image, pred, self._K, self._vehicle_T_camera,
            self.rng, **self._vision_params,
        )  # fmt: skip
        gnss = (_xy_yaw(pr.gnss_world_T_vehicle), pr.gnss_sigma_m) if pr.gnss_valid else None
        vision = _xy_yaw(T_vis) if T_vis is not None else None
        mu = self.fusion.step(pr.speed_mps, pr.yaw_rate_rps, pr.dt_s, gnss, vision)
        if T_vis is not None:
            rest = matrix_to_xyzrpy(T_vis)
        elif pr.gnss_valid:
            rest = matrix_to_xyzrpy(pr.gnss_world_T_vehicle)
        else:
            rest = matrix_to_xyzrpy(pred)
        x = self.fusion.x
        T = xyzrpy_to_matrix([x[0], x[1], rest[2], rest[3], rest[4], x[2]])
        info = {
            "mode_probabilities": [float(m) for m in mu],
            "p_vision": float(mu[1]),
            "gnss_used": gnss is not None,
            **fix.info(),
        }
        return TrackOutput(T, info)


__all__ = [
    "IMM_DEFAULTS",
    "MODE_PRIOR",
    "TRANSITION",
    "ImmFusion",
    "ImmUkfTracker",
    "check_params",
    "measurement_model",
    "mode_noise",
    "motion_model",
]
