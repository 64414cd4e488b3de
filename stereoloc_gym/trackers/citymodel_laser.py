"""``citymodel_laser``: the virtual-city-model tracker with a horizontal 2D laser.

Per tracked frame (Dawood et al.'s laser variant):

1. predict the pose by odometry from the previous estimate
   (:meth:`~stereoloc_gym.trackers.protocol.WholeTracker.odometry_prediction`);
2. height, pitch and roll (``attitude``, below);
3. take the map's virtual scan at that pose
   (:meth:`~stereoloc_gym.trackers.protocol.MapServices.virtual_scan`) and align the
   frame's real scan (``problem.laser_scan``) to it with 2D ICP
   (:func:`~stereoloc_gym.trackers.icp.icp_2d`): the alignment corrects x, y and yaw
   in the laser's plane.

A horizontal scanner sees vertical walls, which say nothing of the car's height,
pitch or roll; two ways to get them (parameter ``attitude``):

- ``"search"``, the paper's: on roads that are not flat the laser's plane at the
  predicted attitude may cut the road ahead or pass over a low wall that the real
  plane hits, so virtual scans at a small grid of candidate attitudes and heights are
  aligned too and the best fit (:attr:`~stereoloc_gym.trackers.icp.Icp2dResult.fit_m`)
  is kept, its attitude and height becoming the estimate's. The search is a
  coordinate search: the 3 x 3 pitch x roll grid (``pitch_deg`` x ``roll_deg``,
  default -1, 0, +1 deg) at the predicted height, then ``dz_m`` (default -0.15, 0,
  +0.15 m) at the best attitude, 11 alignments a frame instead of the product's 27.
  One degree is the step because a 1 deg tilt moves the point where a plane 0.6 m
  above the road meets it to 34 m, inside the scanner's 40 m, a change ICP sees,
  while finer steps are below what a 2 cm range noise tells apart; 0.15 m is a kerb.
  A candidate replaces the prediction's attitude and height only when its fit is
  better by ``min_gain_m`` (default 1 cm, half the RMS of a good fit): on flat roads
  all candidates fit alike to a few millimetres, and a threshold relative to the fit
  (5 %) let noise pick a tilt every few frames, which the next prediction inherits.
- ``"road"`` (default): the car stands on the road, and a city model has its roads.
  Four virtual scans in vertical planes through the vehicle origin (ahead, behind,
  left, right; beams at least 20 deg below the horizon) sample the map's surface
  within ``road_radius_m``; a plane fitted to them
  (:func:`~stereoloc_gym.trackers.road.fit_road_plane`, a kerb left out) gives the
  height (``ride_height_m`` above it) and the road's slope, and the pose is seated on
  it (:func:`~stereoloc_gym.trackers.road.seat_on_road`) before the ICP: pitch from
  the road's slope along the heading, and roll from its crossfall only with
  ``road_roll`` (default off: the simulated car follows the ground's slope along its
  path, not across it, and the crossfall of delft's road surfaces cost 1.1 deg of
  mean roll error against 0.2 deg without it on seed 0). Where the
  map has no road around the car the frame falls back to the search
  (``info["road"]`` is False). The body's own pitch and roll on its suspension (the
  route's wobble, braking, cornering) are not seen this way, nor by the search on
  flat roads with a scanner above the cars: they are the rotation error left.

Measured on urban_grid (60 frames, seeds 0, 1, 4, noise-model depth, the quick
suite's outage from 0.5 s: 55 tracked frames each; ``stereoloc episode --tracker``):
``road`` 0.017 m / 0.45 deg mean error over the tracked frames, ``search`` 0.24 m /
1.34 deg (height and tilt barely observed on flat streets), dead reckoning 1.08 m /
0.81 deg; on delft (its city model's sloped roads, seed 0, same settings) 0.023 m /
0.23 deg against dead reckoning's 0.73 m / 0.41 deg. The map is the world's own static
geometry: the laser's floor on a perfect map.

An alignment that moves the pose by more than ``max_correction_m`` or
``max_correction_deg``, or that keeps fewer than ``min_points`` pairs, is not trusted:
the frame keeps the pose before the ICP (the prediction, seated on the road or
moved to the chosen candidate) and ``info["fallback"]`` says why; a scan with fewer
than ``min_points`` returns keeps the odometry prediction.
"""

from __future__ import annotations

import math
from typing import Any, ClassVar

import numpy as np

from stereoloc_gym.core.geometry import matrix_to_xyzrpy, perturb
from stereoloc_gym.core.rig import ANTENNA_HEIGHT_M
from stereoloc_gym.errors import InvalidValueError
from stereoloc_gym.localization.problem import LocalizationProblem
from stereoloc_gym.trackers.icp import Icp2dResult, icp_2d
from stereoloc_gym.trackers.protocol import FloatArray, TrackerContext, TrackOutput, WholeTracker
from stereoloc_gym.trackers.road import RoadPlane, fit_road_plane, seat_on_road


def _lift(x: float, y: float, yaw: float) -> FloatArray:
    """``(4, 4)`` a planar motion in the laser's x-y plane."""
    c, s = math.cos(yaw), math.sin(yaw)
    T = np.eye(4)
    T[:2, :2] = [[c, -s], [s, c]]
    T[:2, 3] = [x, y]
    return T


def _vertical(x: tuple[float, float, float]) -> FloatArray:
    """``(4, 4)`` a sensor at the vehicle origin whose scan plane is vertical: its x
    axis along ``x`` (vehicle frame, horizontal), its y axis up."""
    T = np.eye(4)
    ax, ay = np.array(x, dtype=np.float64), np.array([0.0, 0.0, 1.0])
    T[:3, :3] = np.column_stack([ax, ay, np.cross(ax, ay)])
    return T


#: The road scans: vertical planes ahead, behind, to the left and to the right.
_VERTICAL = tuple(_vertical(x) for x in ((1, 0, 0), (-1, 0, 0), (0, 1, 0), (0, -1, 0)))


def _grid(name: str, values: Any) -> tuple[float, ...]:
    try:
        out = tuple(float(v) for v in values)
    except TypeError:
        raise InvalidValueError(
            f"citymodel_laser: {name} must be a list of numbers, got {values!r}"
        ) from None
    if not out or 0.0 not in out or not all(math.isfinite(v) for v in out):
        raise InvalidValueError(
            f"citymodel_laser: {name} must be finite numbers including 0, got {values!r}"
        )
    return out


class CityModelLaserTracker(WholeTracker):
    """2D laser ICP against the map's virtual scan (see the module docstring).

    Parameters (``defaults``): ``pitch_deg``, ``roll_deg``, ``dz_m`` (the search grids,
    each including 0), ``min_gain_m`` (the fit improvement, metres, a tilted or
    raised candidate needs), ``max_pair_m``, ``trim``, ``inlier_m``, ``max_iterations`` (the
    ICP's, :func:`~stereoloc_gym.trackers.icp.icp_2d`), ``max_correction_m``,
    ``max_correction_deg`` (largest trusted correction), ``min_points`` (fewest returns
    or pairs trusted), ``attitude`` (``"road"`` or ``"search"``), ``ride_height_m``
    (the vehicle origin's height above the road), ``road_radius_m``, ``road_roll``
    (seat the roll on the road's crossfall too).

    ``info`` of a tracked frame: ``returns`` (real scan returns), ``rmse_m``, ``fit_m``,
    ``inliers``, ``iterations``, ``converged`` (the chosen ICP), ``candidates``
    (alignments run), ``pitch_deg``, ``roll_deg``, ``dz_m`` (the attitude and height
    change from the odometry prediction), ``road`` (seated on the map's road),
    ``fallback`` (why the ICP was not applied, else ``None``).
    """

    name: ClassVar[str] = "citymodel_laser"
    requires: ClassVar[frozenset[str]] = frozenset({"laser", "virtual_scan"})
    defaults: ClassVar[dict[str, Any]] = {
        "pitch_deg": (-1.0, 0.0, 1.0),
        "roll_deg": (-1.0, 0.0, 1.0),
        "dz_m": (-0.15, 0.0, 0.15),
        "min_gain_m": 0.01,
        "max_pair_m": 2.0,
        "trim": 0.8,
        "inlier_m": 0.25,
        "max_iterations": 30,
        "max_correction_m": 2.0,
        "max_correction_deg": 10.0,
        "min_points": 30,
        "attitude": "road",
        "ride_height_m": ANTENNA_HEIGHT_M,
        "road_radius_m": 3.0,
        "road_roll": False,
    }

    def reset(self, context: TrackerContext) -> None:
        p = self.params
        self._pitch = _grid("pitch_deg", p["pitch_deg"])
        self._roll = _grid("roll_deg", p["roll_deg"])
        self._dz = _grid("dz_m", p["dz_m"])
        for key in ("min_gain_m", "max_pair_m", "max_correction_m", "max_correction_deg"):
            v = p[key]
            if not (isinstance(v, (int, float)) and math.isfinite(v) and v >= 0):
                raise InvalidValueError(f"citymodel_laser: {key} must be a number >= 0, got {v!r}")
        if int(p["min_points"]) < 3:
            raise InvalidValueError(
                f"citymodel_laser: min_points must be >= 3, got {p['min_points']!r}"
            )
        if p["attitude"] not in ("road", "search"):
            raise InvalidValueError(
                f"citymodel_laser: attitude must be 'road' or 'search', got {p['attitude']!r}"
            )
        for key in ("ride_height_m", "road_radius_m"):
            v = p[key]
            if not (isinstance(v, (int, float)) and math.isfinite(v) and v > 0):
                raise InvalidValueError(f"citymodel_laser: {key} must be a number > 0, got {v!r}")
        cfg = context.services.laser_config
        assert cfg is not None  # the laser service comes with its configuration
        self._vehicle_T_laser = np.asarray(cfg.vehicle_T_laser, dtype=np.float64)
        self._laser_T_vehicle = np.linalg.inv(self._vehicle_T_laser)

    # ------------------------------------------------------------------ road
    def _road(self, pred: FloatArray) -> RoadPlane | None:
        """The map's road around the predicted position, from four virtual scans in
        vertical planes through the vehicle origin (ahead, behind, left, right)."""
        pts = []
        for sensor in _VERTICAL:
            world_T_sensor = pred @ sensor
            scan = self.context.services.virtual_scan(world_T_sensor @ self._laser_T_vehicle)
            down = scan.valid & (scan.angles_rad <= -math.radians(20.0))
            r, a = scan.ranges_m[down], scan.angles_rad[down]
            local = np.column_stack(
                [r * np.cos(a), r * np.sin(a), np.zeros_like(r), np.ones_like(r)]
            )
            pts.append((local @ world_T_sensor.T)[:, :3])
        return fit_road_plane(
            np.concatenate(pts), pred[:2, 3], radius_m=float(self.params["road_radius_m"])
        )

    # ------------------------------------------------------------------ search
    def _candidate(
        self, pred: FloatArray, pitch_deg: float, roll_deg: float, dz: float
    ) -> FloatArray:
        T = perturb(pred, [0.0, 0.0, 0.0, math.radians(roll_deg), math.radians(pitch_deg), 0.0])
        T[2, 3] += dz
        return T

    def _align(
        self, pose: FloatArray, scan_xy: FloatArray, start: FloatArray
    ) -> Icp2dResult | None:
        virtual = self.context.services.virtual_scan(pose).points_xy()
        p = self.params
        if len(virtual) < int(p["min_points"]):
            return None
        return icp_2d(
            virtual,
            scan_xy,
            start,
            max_iterations=int(p["max_iterations"]),
            max_pair_m=float(p["max_pair_m"]),
            trim=float(p["trim"]),
            inlier_m=float(p["inlier_m"]),
        )

    def _search(
        self, pred: FloatArray, scan_xy: FloatArray, grid: bool = True
    ) -> tuple[tuple[float, float, float], Icp2dResult | None, int]:
        """ICP at ``pred`` and, with ``grid``, the coordinate search around it; returns
        the chosen ``(pitch_deg, roll_deg, dz_m)`` offsets, its ICP and the alignments."""
        gain_m = float(self.params["min_gain_m"])
        best_key = (0.0, 0.0, 0.0)
        best = self._align(pred, scan_xy, np.zeros(3))
        tried = 1
        if best is None or not grid:
            return best_key, best, tried
        if not best.converged:
            # the candidates start where the nominal ended: let the nominal finish first,
            # so that no candidate wins by its extra iterations alone
            again = self._align(pred, scan_xy, best.pose)
            tried += 1
            if again is not None:
                best = again
        start = best.pose
        nominal_fit = best.fit_m

        def better(r: Icp2dResult | None, ref: Icp2dResult) -> bool:
            return r is not None and r.fit_m < nominal_fit - gain_m and r.fit_m < ref.fit_m

        for pitch in self._pitch:
            for roll in self._roll:
                if pitch == 0.0 and roll == 0.0:
                    continue
                r = self._align(self._candidate(pred, pitch, roll, 0.0), scan_xy, start)
                tried += 1
                if better(r, best):
                    best, best_key = r, (pitch, roll, 0.0)
        for dz in self._dz:
            if dz == 0.0:
                continue
            r = self._align(self._candidate(pred, best_key[0], best_key[1], dz), scan_xy, start)
            tried += 1
            if better(r, best):
                best, best_key = r, (best_key[0], best_key[1], dz)
        return best_key, best, tried

    # ------------------------------------------------------------------ frame
    def track(self, problem: LocalizationProblem, initialize: bool) -> TrackOutput:
        """One tracked frame: odometry prediction corrected by laser ICP (module docstring)."""
        pred = self.odometry_prediction(problem)
        p = self.params
        scan_xy = problem.laser_scan.points_xy()
        info: dict[str, Any] = {
            "returns": int(len(scan_xy)),
            "rmse_m": None,
            "fit_m": None,
            "inliers": 0,
            "iterations": 0,
            "converged": False,
            "candidates": 0,
            "pitch_deg": 0.0,
            "roll_deg": 0.0,
            "dz_m": 0.0,
            "road": False,
            "fallback": None,
        }
        if len(scan_xy) < int(p["min_points"]):
            info["fallback"] = f"{len(scan_xy)} laser returns (< min_points {p['min_points']})"
            return TrackOutput(pred, info)
        base = pred
        plane = self._road(pred) if p["attitude"] == "road" else None
        if plane is not None:
            base = seat_on_road(pred, plane, float(p["ride_height_m"]), roll=bool(p["road_roll"]))
        info["road"] = plane is not None
        (pitch, roll, dz), res, tried = self._search(base, scan_xy, grid=plane is None)
        info["candidates"] = tried
        if res is None:
            info["fallback"] = "the virtual scan at the prediction has too few returns"
            return TrackOutput(base, info)
        cand = self._candidate(base, pitch, roll, dz)
        change = matrix_to_xyzrpy(np.linalg.inv(pred) @ cand)
        info.update(
            rmse_m=res.rmse_m,
            fit_m=res.fit_m,
            inliers=res.inliers,
            iterations=res.iterations,
            converged=res.converged,
            pitch_deg=float(np.degrees(change[4])),
            roll_deg=float(np.degrees(change[3])),
            dz_m=float(cand[2, 3] - pred[2, 3]),
        )
        moved = math.hypot(res.x_m, res.y_m)
        turned = abs(math.degrees(res.yaw_rad))
        if moved > float(p["max_correction_m"]) or turned > float(p["max_correction_deg"]):
            info["fallback"] = f"correction {moved:.2f} m / {turned:.1f} deg too large"
            return TrackOutput(cand, info)
        if res.inliers < int(p["min_points"]):
            info["fallback"] = f"{res.inliers} ICP pairs (< min_points {p['min_points']})"
            return TrackOutput(cand, info)
        world_T_laser = cand @ self._vehicle_T_laser @ _lift(res.x_m, res.y_m, res.yaw_rad)
        return TrackOutput(world_T_laser @ self._laser_T_vehicle, info)


__all__ = ["CityModelLaserTracker"]
