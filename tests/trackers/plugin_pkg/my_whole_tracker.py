"""A third-party whole-approach tracker: the odometry prediction refined by the depth
cost over a small fixed set of lateral offsets."""

import numpy as np

from stereoloc_gym.core.geometry import perturb
from stereoloc_gym.trackers import TrackOutput, WholeTracker


class OdometryCost(WholeTracker):
    name = "odometry_cost"
    requires = frozenset({"images"})
    defaults = {"offsets_m": (-0.4, -0.2, 0.0, 0.2, 0.4)}
    counts_evaluations = True

    def reset(self, context):
        self.image_shape = (context.rig.height, context.rig.width, 3)

    def track(self, problem, initialize):
        assert problem.left_image.shape == self.image_shape
        pred = self.odometry_prediction(problem)
        cands = np.array(
            [perturb(pred, [0.0, d, 0.0, 0.0, 0.0, 0.0]) for d in self.params["offsets_m"]]
        )
        costs = problem.cost(cands)
        best = int(np.argmin(costs))
        return TrackOutput(cands[best], {"offset_m": float(self.params["offsets_m"][best])})
