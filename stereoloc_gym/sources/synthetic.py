"""Episode sources: where the env reads each frame from.

The env consumes an :class:`EpisodeSource`: a rig, a map, and per frame a
:class:`SensorFrame` (stereo images and/or depth, GNSS-INS reading with its validity,
odometry, timestamp) plus the ground truth that only the scorer sees. The synthetic
world is one source (:class:`SyntheticSource`); recorded drives are others. Nothing
in the env or the trackers may assume the world is synthetic.
"""

from __future__ import annotations

import numpy as np
from numpy.typing import NDArray

from stereoloc_gym.config.schema import Scenario
from stereoloc_gym.core.rig import StereoRig
from stereoloc_gym.core.seeding import child_rngs
from stereoloc_gym.errors import FrameIndexError, StateError
from stereoloc_gym.render.renderer import WorldRenderer
from stereoloc_gym.sensing.frames import GnssSample, SensorFrame
from stereoloc_gym.sources.scene import scenario_world_and_map
from stereoloc_gym.world.types import Actor, Trajectory


class SyntheticSource:
    """A simulated drive through a scenario's world.

    Per episode (:meth:`reset`) it draws the route, the clutter, the GNSS-INS and
    odometry noise and the stereo noise from independent child generators of the
    episode generator, so changing one never shifts the draws of another.

    Args:
        scenario: the loaded scenario.
        backend: rendering backend (``"pyrender"``).
    """

    def __init__(self, scenario: Scenario, backend: str = "pyrender") -> None:
        self.scenario = scenario
        self.rate_hz = scenario.rate_hz
        self.num_frames = scenario.episode_frames
        self.rig = StereoRig.from_config(scenario.rig)
        self.world, self.map_model = scenario_world_and_map(scenario)
        self._backend = backend
        self._renderer: WorldRenderer | None = None
        self.trajectory: Trajectory | None = None
        self.actors: tuple[Actor, ...] = ()

    def reset(self, rng: np.random.Generator, *, trajectory: Trajectory | None = None) -> None:
        """Draw an episode: route, clutter, sensor noise.

        Args:
            rng: the episode's generator.
            trajectory: drive this route instead of drawing one (the mapping drive);
                the route's generator is drawn all the same, so the other draws do not
                shift.
        """
        from stereoloc_gym.sensing import sensors
        from stereoloc_gym.world.clutter import generate_clutter
        from stereoloc_gym.world.route import generate_route

        s = self.scenario
        r_route, r_clutter, r_gnss, r_odo, self._r_stereo = child_rngs(rng, 5)
        if s.route.seed:
            # the route from its own seed and the episode's draw (the other draws stay)
            r_route = np.random.default_rng([int(s.route.seed), int(r_route.integers(2**63))])
        if trajectory is None:
            trajectory = generate_route(self.world, s.route, s.rate_hz, s.episode_frames, r_route)
        self.trajectory = traj = trajectory
        self.actors = generate_clutter(self.world, traj, s.clutter, r_clutter)
        xy = traj.world_T_vehicle[:, :2, 3]
        self.outage = sensors.outage_mask(traj.t_s, xy, s.outages, self.world.zones)
        self.gnss = sensors.simulate_gnss(
            traj, s.gnss, self.outage, self.world.sky_openness(xy), r_gnss
        )
        self.odometry = sensors.simulate_odometry(traj, s.odometry, r_odo)
        if self._renderer is None:
            # the noise model perturbs the rendered depth: it must be exact at pixel
            # centres, so that mode renders single-sampled (aliased colour)
            msaa = self.scenario.stereo.mode == "sgbm"
            self._renderer = WorldRenderer(
                self.world.parts, self.actors, self.rig, self._backend, multisample=msaa
            )
        else:
            self._renderer.set_actors(self.actors)
        self._stereo_noise_seeds = self._r_stereo.integers(0, 2**63 - 1, size=len(traj))

    def _require_episode(self) -> Trajectory:
        if self.trajectory is None:
            raise StateError("SyntheticSource.frame() called before reset()")
        return self.trajectory

    def frame(self, k: int, *, labels: bool = False) -> SensorFrame:
        from stereoloc_gym.sensing.stereo import noise_model_depth

        traj = self._require_episode()
        if not 0 <= k < len(traj):
            raise FrameIndexError(f"frame {k} outside the episode of {len(traj)} frames")
        if self._renderer is None:
            raise StateError("SyntheticSource.frame() called after close()")
        self._renderer.set_frame(k)
        world_T_left = traj.world_T_vehicle[k] @ self.rig.vehicle_T_camera
        sgbm = self.scenario.stereo.mode == "sgbm"
        left = self._renderer.render(world_T_left, color=True, labels=labels)
        right = None
        depth = None
        if sgbm:
            right = self._renderer.render(world_T_left @ self.rig.left_T_right, color=True).color
        else:
            res = noise_model_depth(
                left.depth_m,
                self.scenario.stereo,
                self.rig.fx,
                self.rig.baseline_m,
                self.rig.max_depth_m,
                np.random.default_rng(int(self._stereo_noise_seeds[k])),
            )
            depth = res.depth_m
        g = self.gnss
        return SensorFrame(
            index=k,
            t_s=float(traj.t_s[k]),
            left=left.color,
            right=right,
            depth_m=depth,
            gnss=GnssSample.from_arrays(g.valid, g.world_p_antenna, g.rpy_rad, g.sigma_m, k),
            speed_mps=float(self.odometry.speed_mps[k]),
            yaw_rate_rps=float(self.odometry.yaw_rate_rps[k]),
            world_T_vehicle_true=traj.world_T_vehicle[k].copy(),
            true_depth_m=left.depth_m,
            labels=left.labels,
        )

    def right_image(self, k: int) -> NDArray[np.uint8]:
        """``(H, W, 3) uint8`` the right camera's image of frame ``k``, rendered on
        demand (the noise-model depth mode renders only the left one per frame)."""
        traj = self._require_episode()
        if not 0 <= k < len(traj):
            raise FrameIndexError(f"frame {k} outside the episode of {len(traj)} frames")
        if self._renderer is None:
            raise StateError("SyntheticSource.right_image() called after close()")
        self._renderer.set_frame(k)
        world_T_left = traj.world_T_vehicle[k] @ self.rig.vehicle_T_camera
        view = self._renderer.render(world_T_left @ self.rig.left_T_right, color=True)
        assert view.color is not None
        return view.color

    def true_trajectory(self) -> NDArray[np.float64]:
        return self._require_episode().world_T_vehicle.copy()

    def gnss_valid(self) -> NDArray[np.bool_]:
        self._require_episode()
        return np.asarray(self.gnss.valid, dtype=bool).copy()

    def close(self) -> None:
        if self._renderer is not None:
            self._renderer.close()
            self._renderer = None
