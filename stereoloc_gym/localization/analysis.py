"""How well the depth cost constrains each direction of the pose (observability).

Depth barely changes when a car moves along a street of flat facades, so the cost
is flat along the street unless the world has what real streets have (relief,
cross streets, poles, trees, parked cars). :func:`observability` measures, at a
pose, the rise of the cost for offsets along the vehicle's heading (along the
street), across it, and in yaw, and the curvature in each direction;
:func:`argmin_bias` finds where the minimum lies along an axis, to compare cost
variants. ``python -m stereoloc_gym.localization.analysis`` prints the table for sampled poses
of ``urban_grid``.
"""

from __future__ import annotations

import argparse
import dataclasses
from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from stereoloc_gym.core.geometry import perturb
from stereoloc_gym.localization.problem import LocalizationProblem


@dataclass(frozen=True)
class Observability:
    """Cost response at one pose.

    Attributes:
        cost_at_pose: cost at the evaluated pose (px).
        rise_along, rise_across: mean cost increase for +-``step_m`` along / across
            the heading (px).
        rise_yaw: mean cost increase for +-``step_deg`` of yaw (px).
        curvature_along_px_per_m2, curvature_across_px_per_m2: second differences.
        curvature_yaw_px_per_deg2: second difference in yaw.
        step_m, step_deg: the offsets used.
    """

    cost_at_pose: float
    rise_along: float
    rise_across: float
    rise_yaw: float
    curvature_along_px_per_m2: float
    curvature_across_px_per_m2: float
    curvature_yaw_px_per_deg2: float
    step_m: float
    step_deg: float


def observability(
    problem: LocalizationProblem,
    world_T_vehicle: NDArray[np.float64],
    step_m: float = 1.0,
    step_deg: float = 2.0,
) -> Observability:
    """Cost rise and curvature along, across and in yaw at a pose (7 evaluations)."""
    r = np.radians(step_deg)
    deltas = np.array(
        [
            [0, 0, 0, 0, 0, 0],
            [step_m, 0, 0, 0, 0, 0],
            [-step_m, 0, 0, 0, 0, 0],
            [0, step_m, 0, 0, 0, 0],
            [0, -step_m, 0, 0, 0, 0],
            [0, 0, 0, 0, 0, r],
            [0, 0, 0, 0, 0, -r],
        ],
        dtype=np.float64,
    )
    c = problem.cost(perturb(world_T_vehicle, deltas))
    rise = [(c[i] + c[i + 1]) / 2 - c[0] for i in (1, 3, 5)]
    curv = [(c[i] + c[i + 1] - 2 * c[0]) for i in (1, 3, 5)]
    return Observability(
        cost_at_pose=float(c[0]),
        rise_along=float(rise[0]),
        rise_across=float(rise[1]),
        rise_yaw=float(rise[2]),
        curvature_along_px_per_m2=float(curv[0] / step_m**2),
        curvature_across_px_per_m2=float(curv[1] / step_m**2),
        curvature_yaw_px_per_deg2=float(curv[2] / step_deg**2),
        step_m=step_m,
        step_deg=step_deg,
    )


def argmin_bias(
    problem: LocalizationProblem,
    world_T_vehicle: NDArray[np.float64],
    axis: int = 0,
    half_range: float = 1.0,
    steps: int = 21,
) -> float:
    """Offset (m or rad) along ``axis`` of the delta vector where the cost is lowest."""
    offsets = np.linspace(-half_range, half_range, steps)
    deltas = np.zeros((steps, 6))
    deltas[:, axis] = offsets
    c = problem.cost(perturb(world_T_vehicle, deltas))
    return float(offsets[int(np.argmin(c))])


def with_comparison(problem: LocalizationProblem, comparison: str) -> LocalizationProblem:
    """The same problem scored with another comparison (``"disparity"``/``"depth"``).

    The variant spends the problem's budget (:meth:`LocalizationProblem.variant`).
    """
    cfg = dataclasses.replace(problem.cost_config, comparison=comparison)
    return problem.variant(cost_config=cfg)


def survey(scenario: str = "urban_grid", frames: int = 8, stride: int = 25, seed: int = 0):
    """Observability and argmin bias at ``frames`` poses sampled along an episode.

    Returns:
        A list of dicts, one per sampled frame.
    """
    import gymnasium as gym

    env = gym.make(
        "stereoloc_gym:StereoLoc-v0",
        scenario=scenario,
        episode_frames=frames * stride,
        divergence_m=1.0e6,
    )
    rows = []
    try:
        env.reset(seed=seed)
        u = env.unwrapped
        truth = u.source.true_trajectory()
        for k in range(frames * stride):
            if k % stride == stride // 2:
                p = u.problem()
                ob = observability(p, truth[k])
                rows.append(
                    {
                        "frame": k,
                        **dataclasses.asdict(ob),
                        "argmin_along_disparity_m": argmin_bias(p, truth[k]),
                        "argmin_along_depth_m": argmin_bias(with_comparison(p, "depth"), truth[k]),
                    }
                )
            env.step(u.encode_pose(truth[k]))
    finally:
        env.close()
    return rows


def main(argv: list[str] | None = None) -> None:
    """Print the observability table of a scenario."""
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--scenario", default="urban_grid")
    ap.add_argument("--frames", type=int, default=8)
    ap.add_argument("--seed", type=int, default=0)
    a = ap.parse_args(argv)
    rows = survey(a.scenario, a.frames, seed=a.seed)
    print(format_table(rows))


def format_table(rows: list[dict]) -> str:
    """A plain-text table of :func:`survey` rows, with the median of each column."""
    cols = [
        ("frame", "frame", "{:d}"),
        ("cost_at_pose", "cost@true px", "{:.3f}"),
        ("rise_along", "rise 1m along", "{:.3f}"),
        ("rise_across", "rise 1m across", "{:.3f}"),
        ("rise_yaw", "rise 2deg yaw", "{:.3f}"),
        ("argmin_along_disparity_m", "argmin disp m", "{:+.1f}"),
        ("argmin_along_depth_m", "argmin depth m", "{:+.1f}"),
    ]
    lines = [" | ".join(h for _, h, _ in cols)]
    for r in rows:
        lines.append(" | ".join(f.format(r[k]) for k, _, f in cols))
    med = {k: float(np.median([r[k] for r in rows])) for k, _, _ in cols[1:]}
    lines.append("median | " + " | ".join(f.format(med[k]) for k, _, f in cols[1:]))
    ratio_x = med["rise_across"] / max(med["rise_along"], 1e-12)
    ratio_y = med["rise_yaw"] / max(med["rise_along"], 1e-12)
    lines.append(f"across/along = {ratio_x:.2f}, yaw(2deg)/along(1m) = {ratio_y:.2f}")
    return "\n".join(lines)


if __name__ == "__main__":
    main()
