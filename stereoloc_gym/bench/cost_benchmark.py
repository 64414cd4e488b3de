"""Benchmark of the cost backends: reference (pyrender) against fast (ray casting, splats).

``python -m stereoloc_gym.bench.cost_benchmark`` prints, in one run and on the same frames
of the ``urban_grid`` scenario (SGBM stereo):

a. MPML at 250 evaluations per frame: ms per frame with each backend and the ratio
   (each frame's search starts from the same history with the same seed);
b. scaling of the fast backend with the number of sampled cells (256/1024/4096), the
   candidates of one call (1/25/250/1000), and the size of the map: urban_grid cropped
   to ~10k triangles, urban_grid (~80k), and urban_grid plus 12 copies set 400 m apart
   (~1M triangles; the vehicle's neighbourhood is the same), each also as a point
   cloud sampled on the same surfaces, with the resident memory they take.

c. the mesh tracer alone on the same rays of one frame: embreex's ``rtcIntersect1``
   per ray against the packet tracer on 1 and 2 threads, with their equality;

d. ``agreement``: the fast backend against the reference on 250 candidates per frame
   (:mod:`stereoloc_gym.bench.cost_agreement`): share of sampled cells within 1 cm or
   0.5 %, Spearman of the cost; on the scenario's own map and, for a mesh scenario,
   on the point cloud of the map-size table.

``--quick`` runs fewer frames and leaves out the 1M maps and the reference on the
map-size table; ``--parts`` picks parts (``mpml,cells,candidates,maps,tracer,
agreement``); ``--scenario`` takes the frames from another scenario (``maps`` and
``tracer`` need a mesh map): ``--scenario kitti06_clip --parts mpml,agreement``
measures the point backend on the real clip.
"""

from __future__ import annotations

import argparse
import gc
import os
import statistics
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass

import gymnasium as gym
import numba
import numpy as np
import trimesh
from numpy.typing import NDArray

from stereoloc_gym.bench.cost_agreement import (
    Agreement,
    agreement,
    map_backends,
    problem_backends,
)
from stereoloc_gym.config.loading import load_scenario
from stereoloc_gym.core.geometry import perturb
from stereoloc_gym.errors import StateError
from stereoloc_gym.fast import embree
from stereoloc_gym.fast.select import fast_backend_for
from stereoloc_gym.localization.problem import LocalizationProblem
from stereoloc_gym.maps.model import MapModel
from stereoloc_gym.optimizers import checked_solve, make_optimizer
from stereoloc_gym.render.renderer import MapRenderer
from stereoloc_gym.tracking.task import make_frame_task
from stereoloc_gym.tracking.tracker import Tracker

PARTS = ("mpml", "cells", "candidates", "maps", "tracer", "agreement")
#: Parts that build on the scenario's mesh.
MESH_PARTS = ("maps", "tracer")


@dataclass
class Frame:
    """A tracked frame: its problem and the estimates the search starts from."""

    k: int
    problem: LocalizationProblem
    history: NDArray[np.float64]
    truth: NDArray[np.float64]


def rss_mb() -> float:
    """Resident set size of this process, MiB (``VmRSS``)."""
    with open("/proc/self/status") as f:
        for line in f:
            if line.startswith("VmRSS:"):
                return int(line.split()[1]) / 1024.0
    raise StateError("/proc/self/status has no VmRSS line")


def collect_frames(
    n_frames: int, seed: int = 0, scenario: str = "urban_grid"
) -> tuple[gym.Env, list[Frame]]:
    """Run MPML (fast backend) on ``scenario`` and keep ``n_frames`` tracked frames (or
    as many as its episode has)."""
    env = gym.make("stereoloc_gym:StereoLoc-v0", scenario=scenario, backend="fast")
    env.reset(seed=seed)
    u = env.unwrapped
    tracker = Tracker("mpml", u.scenario.tracker, np.random.default_rng(seed))
    truth = u.source.true_trajectory()
    frames: list[Frame] = []
    k = 0
    while len(frames) < n_frames:
        p = u.problem()
        history = np.array(tracker._history[-2:]) if tracker._history else None
        step = tracker.step(p)
        if step.mode == "track" and not step.reinitialized and history is not None:
            frames.append(Frame(k, p, history, truth[k]))
        _, _, terminated, truncated, _ = env.step(u.encode_pose(step.estimate))
        k += 1
        if terminated or truncated:
            break
    if not frames:
        raise StateError(f"{scenario}: no tracked frame to benchmark")
    return env, frames


def _ms(fn: Callable[[], object]) -> float:
    t0 = time.perf_counter()
    fn()
    return (time.perf_counter() - t0) * 1e3


def _ms_cpu(fn: Callable[[], object]) -> tuple[float, float]:
    """Wall and process CPU (all threads) milliseconds of ``fn()``."""
    c0, t0 = time.process_time(), time.perf_counter()
    fn()
    return (time.perf_counter() - t0) * 1e3, (time.process_time() - c0) * 1e3


def bench_mpml(env: gym.Env, frames: Sequence[Frame], backends: Sequence[str]) -> dict:
    """ms per frame of MPML's search (250 evaluations) per backend, interleaved per frame:
    ``{backend: [(wall_ms, cpu_ms), ...]}``."""
    u = env.unwrapped
    cfg = u.scenario.tracker
    times: dict[str, list[tuple[float, float]]] = {b: [] for b in backends}
    for f in frames:
        for b in backends:
            opt = make_optimizer("mpml", np.random.default_rng([7, f.k]))
            task = make_frame_task(f.problem.variant(backend=b), opt, cfg, f.history)
            res = None

            def solve(task=task, opt=opt) -> None:
                nonlocal res
                res = checked_solve(opt, task)

            times[b].append(_ms_cpu(solve))
            assert res is not None and res.evaluations == 250, res
    return times


def _mpml_shape(
    depth: Callable[[NDArray[np.float64], NDArray[np.int64]], NDArray[np.float32]],
    cams: NDArray[np.float64],
    cells: NDArray[np.int64],
    batch: int = 5,
) -> float:
    """ms to evaluate ``cams`` in MPML-sized batches."""

    def run() -> None:
        for i in range(0, len(cams), batch):
            depth(cams[i : i + batch], cells)

    return _ms(run)


def _cams(u, f: Frame, n: int, seed: int) -> NDArray[np.float64]:
    rng = np.random.default_rng([seed, f.k])
    d = np.concatenate([rng.normal(0, 0.3, (n, 3)), rng.normal(0, 0.01, (n, 3))], axis=1)
    return perturb(f.history[-1], d) @ u.rig.vehicle_T_camera


def stride_cells(used: NDArray[np.bool_], n: int) -> NDArray[np.int64]:
    """``n`` cells by the cost's stride rule over the used cells (or the whole grid when
    fewer are used)."""
    cells = np.argwhere(used)
    if len(cells) < n:
        cells = np.argwhere(np.ones_like(used))
    return cells[np.floor(np.arange(n) * (len(cells) / n)).astype(int)]


def bench_tracer(env: gym.Env, frames: Sequence[Frame], repeats: int = 5) -> list[tuple]:
    """The same rays (250 candidates of a frame x its cells, in MPML's batches of 5)
    through embreex's ``rtcIntersect1`` per ray and through the packet tracer on 1 and 2
    threads: ``[(tracer, median ms, ns per ray, equal to embreex)]``."""
    u = env.unwrapped
    rc = u.ray_caster
    f = frames[0]
    cams = _cams(u, f, 250, 1)
    cells = f.problem.cells
    rc.depth_at_cells(cams[:5], cells)  # the frame's tiles are active
    tris = rc._tris[rc._window.items] if rc._window is not None else rc._tris
    rays_t, range_m = rc._rays_of(cells), rc.range_m
    ref_scene = embree.reference_scene(tris)
    scene, buffers = embree.TriangleScene(tris), embree.PacketBuffers(2)

    def single() -> NDArray[np.float32]:
        return np.concatenate([
            embree.reference_z_depth(ref_scene, cams[i : i + 5], rays_t, range_m)
            for i in range(0, len(cams), 5)
        ])  # fmt: skip

    def packets(threads: int) -> NDArray[np.float32]:
        return np.concatenate([
            embree.trace_z_depth(scene, cams[i : i + 5], rays_t, range_m, buffers, threads)
            for i in range(0, len(cams), 5)
        ])  # fmt: skip

    ref = single()
    rows = []
    rays = len(cams) * len(cells)
    for name, fn in (("embreex, rtcIntersect1 per ray, 1 thread", single),
                     ("packets of 8, 1 thread", lambda: packets(1)),
                     ("packets of 8, 2 threads", lambda: packets(2))):  # fmt: skip
        same = bool(np.array_equal(fn(), ref))
        ms = statistics.median(_ms(fn) for _ in range(repeats))
        rows.append((name, ms, 1e6 * ms / rays, same))
    return rows


def bench_cells(env: gym.Env, frames: Sequence[Frame]) -> list[tuple[int, float]]:
    """Fast backend ms per frame (250 candidates, batches of 5) vs sampled cells."""
    u = env.unwrapped
    out = []
    for n in (256, 1024, 4096):
        per = [
            _mpml_shape(
                u.ray_caster.depth_at_cells,
                _cams(u, f, 250, 1),
                stride_cells(f.problem.used_cells, n),
            )
            for f in frames
        ]
        out.append((n, statistics.median(per)))
    return out


def bench_candidates(env: gym.Env, frames: Sequence[Frame], reference: bool) -> list[tuple]:
    """ms of one cost call of N candidates, fast and reference."""
    out = []
    for n in (1, 25, 250, 1000):
        row = [n]
        for b in ("fast", "pyrender"):
            if b == "pyrender" and (not reference or n > 250):
                row.append(None)
                continue
            per = []
            for f in frames:
                p = f.problem.variant(backend=b)
                T = perturb(f.history[-1], np.random.default_rng(f.k).normal(0, 0.1, (n, 6)))
                per.append(_ms(lambda p=p, T=T: p.cost(T)))
            row.append(statistics.median(per))
        out.append(tuple(row))
    return out


def _tiled(tris: NDArray[np.float32], copies: int, gap_m: float) -> NDArray[np.float32]:
    """``tris`` plus ``copies`` copies on a grid, ``gap_m`` apart beyond its extent."""
    lo, hi = tris[..., :2].min(axis=(0, 1)), tris[..., :2].max(axis=(0, 1))
    step = (hi - lo) + gap_m
    side = int(np.ceil(np.sqrt(copies + 1)))
    out = [tris]
    for i in range(side * side):
        if i == 0 or len(out) > copies:
            continue
        off = np.array([i % side * step[0], i // side * step[1], 0.0], np.float32)
        out.append(tris + off)
    return np.concatenate(out)


def map_variants(
    u, frames: Sequence[Frame], quick: bool, points_per_triangle: float = 6.0
) -> list[tuple[str, MapModel]]:
    """The map-size ladder (mesh and point equivalents) around the frames' track."""
    parts = u.source.map_model.parts
    mesh = trimesh.util.concatenate([p.mesh for p in parts])
    tris = np.asarray(mesh.vertices, np.float32)[np.asarray(mesh.faces)]
    track = np.array([f.truth[:2, 3] for f in frames])
    dist = np.min(
        np.linalg.norm(tris[:, :, :2].mean(axis=1)[:, None] - track[None], axis=2), axis=1
    )
    crop = tris[np.argsort(dist)[:10_000]]
    ladder = [("urban_grid crop", crop), ("urban_grid", tris)]
    if not quick:
        ladder.append(("urban_grid x13", _tiled(tris, 12, 400.0)))
    out = []
    for name, t in ladder:
        m = trimesh.Trimesh(t.reshape(-1, 3), np.arange(len(t) * 3).reshape(-1, 3), process=False)
        out.append((f"mesh {name}", MapModel(kind="mesh", mesh=m)))
    n_pts = int(points_per_triangle * len(tris))
    pts, _ = trimesh.sample.sample_surface(mesh, n_pts, seed=0)
    pts = pts.astype(np.float32)
    near = np.min(np.linalg.norm(pts[:, None, :2] - track[None], axis=2), axis=1)
    crop_pts = pts[np.argsort(near)[: int(points_per_triangle * 10_000)]]
    out.append(("points urban_grid crop", MapModel(kind="points", points_m=crop_pts)))
    out.append(("points urban_grid", MapModel(kind="points", points_m=pts)))
    if not quick:
        big = _tiled(pts[:, None, :], 12, 400.0)[:, 0]
        out.append(("points urban_grid x13", MapModel(kind="points", points_m=big)))
    return out


def bench_maps(env: gym.Env, frames: Sequence[Frame], quick: bool, reference: bool) -> list:
    """ms per frame (250 candidates in batches of 5) and memory vs map size."""
    u = env.unwrapped
    rows = []
    for name, mm in map_variants(u, frames, quick):
        size = len(mm.points_m) if mm.kind == "points" else len(mm.mesh.faces)
        gc.collect()
        r0 = rss_mb()
        ref = MapRenderer(mm, u.rig, factor=u.scenario.cost.downsample)
        r1 = rss_mb()
        t0 = time.perf_counter()
        fast = fast_backend_for(ref)
        build_s = time.perf_counter() - t0
        cams = [_cams(u, f, 250, 2) for f in frames]
        cells = [f.problem.cells for f in frames]
        per_frame = [
            _mpml_shape(fast.depth_at_cells, c, k) for c, k in zip(cams, cells, strict=True)
        ]
        # the first frame also builds the active set and the first view's clusters
        ms_fast = (statistics.median(per_frame), statistics.fmean(per_frame[1:] or per_frame))
        culls = getattr(fast, "culls", None)
        r2 = rss_mb()
        ms_ref = None
        if reference:
            ms_ref = statistics.median(
                _mpml_shape(ref.depth_at_cells, c, k)
                for c, k in list(zip(cams, cells, strict=True))[:2]
            )
        active = getattr(fast, "active_triangles", None) or getattr(fast, "active_points", 0)
        rows.append((name, size, active, ms_fast, culls, ms_ref, r2 - r1, r1 - r0, build_s))
        ref.close()
        del ref, fast, mm
    return rows


def bench_agreement(
    env: gym.Env, frames: Sequence[Frame], quick: bool, n: int = 250
) -> list[Agreement]:
    """Fast against reference on ``n`` candidates per frame (sigma 0.3 m, 0.01 rad):
    the scenario's own map, and the point cloud of (b3) when the map is a mesh."""
    u = env.unwrapped
    poses = []
    for f in frames:
        rng = np.random.default_rng([3, f.k])
        d = np.concatenate([rng.normal(0, 0.3, (n, 3)), rng.normal(0, 0.01, (n, 3))], axis=1)
        poses.append(perturb(f.history[-1], d))
    problems = [f.problem for f in frames]
    kind = u.source.map_model.kind
    name = f"{u.scenario.name} ({kind}, the scenario's map)"
    rows = [agreement(name, [problem_backends(p) for p in problems], poses)]
    if kind == "mesh":
        mm = dict(map_variants(u, frames, quick=True))["points urban_grid"]
        backends, close = map_backends(mm, problems)
        try:
            label = f"{u.scenario.name} ({len(mm.points_m):,} points on its surfaces)"
            rows.append(agreement(label, backends, poses))
        finally:
            close()
    return rows


def _threading_layer() -> str:
    """numba's threading layer (``omp`` where libgomp is installed, else ``workqueue``)."""
    try:
        return str(numba.threading_layer())
    except ValueError:  # no parallel kernel has run yet
        return "not started"


def _fmt(v: float | None, spec: str = ".1f") -> str:
    return "-" if v is None else format(v, spec)


def main(argv: Sequence[str] | None = None) -> int:
    """Run the benchmark and print its tables (Markdown)."""
    ap = argparse.ArgumentParser(prog="python -m stereoloc_gym.bench.cost_benchmark")
    ap.add_argument("--quick", action="store_true", help="fewer frames, no 1M maps")
    ap.add_argument("--parts", default=",".join(PARTS), help=f"comma list of {PARTS}")
    ap.add_argument("--frames", type=int, default=None, help="tracked frames (default 10, quick 4)")
    ap.add_argument("--no-reference", action="store_true", help="fast backend only in (b)")
    ap.add_argument(
        "--scenario", default="urban_grid", help="scenario of the frames (default urban_grid)"
    )
    args = ap.parse_args(argv)
    parts = [p.strip() for p in args.parts.split(",") if p.strip()]
    bad = [p for p in parts if p not in PARTS]
    if bad:
        ap.error(f"unknown part(s) {bad}; choose from {PARTS}")
    n = args.frames or (4 if args.quick else 10)
    map_kind = load_scenario(args.scenario).map.kind
    if map_kind != "mesh" and any(p in MESH_PARTS for p in parts):
        ap.error(f"parts {MESH_PARTS} need a mesh map; {args.scenario}'s map.kind is {map_kind!r}")
    env, frames = collect_frames(n, scenario=args.scenario)
    kind = env.unwrapped.source.map_model.kind
    cores = len(os.sched_getaffinity(0))
    cells = len(frames[0].problem.cells)
    print(f"# cost backends on {args.scenario} ({kind} map): {len(frames)} tracked frames, "
          f"{cells} sampled cells, "
          f"{cores} CPU cores, load average {os.getloadavg()[0]:.1f}, "
          f"numba threading layer {_threading_layer()}; reference rendered by "
          f"{env.unwrapped.map_renderer.gl_renderer()}\n")  # fmt: skip
    if "mpml" in parts:
        t = bench_mpml(env, frames, ("pyrender", "fast"))
        wall = {b: statistics.median(w for w, _ in v) for b, v in t.items()}
        print("## (a) MPML, 250 evaluations per frame\n")
        print("| backend | ms/frame (median) | ms/frame (mean) | CPU ms/frame (median) |")
        print("|---|---:|---:|---:|")
        for b, v in t.items():
            mean = statistics.mean(w for w, _ in v)
            cpu = statistics.median(c for _, c in v)
            print(f"| {b} | {wall[b]:.1f} | {mean:.1f} | {cpu:.1f} |")
        print(f"\nspeed-up (median wall time): {wall['pyrender'] / wall['fast']:.1f}x\n")
    if "cells" in parts:
        print("## (b1) fast backend vs sampled cells (250 candidates, batches of 5)\n")
        print("| cells | ms/frame |\n|---:|---:|")
        for c, ms in bench_cells(env, frames):
            print(f"| {c} | {ms:.1f} |")
        print()
    if "candidates" in parts:
        print("## (b2) one cost call vs candidates (1024 cells)\n")
        print("| candidates | fast ms | reference ms | fast us/candidate |\n|---:|---:|---:|---:|")
        for n_c, f_ms, r_ms in bench_candidates(env, frames, not args.no_reference):
            print(f"| {n_c} | {f_ms:.2f} | {_fmt(r_ms)} | {1e3 * f_ms / n_c:.0f} |")
        print()
    if "maps" in parts:
        print("## (b3) map size (250 candidates per frame, batches of 5)\n")
        head = ["map", "primitives", "active", "fast ms/frame (median)"]
        head += ["fast ms/frame (mean, frames 2+)", "view culls", "reference ms/frame"]
        head += ["fast RSS +MiB", "reference RSS +MiB", "fast build s"]
        print("| " + " | ".join(head) + " |\n|---|" + "---:|" * (len(head) - 1))
        ref_maps = not args.no_reference and not args.quick
        for name, size, active, f_ms, culls, r_ms, f_mem, r_mem, b_s in bench_maps(
            env, frames, args.quick, ref_maps
        ):
            cols = [name, f"{size:,}", f"{active:,}", f"{f_ms[0]:.1f}", f"{f_ms[1]:.1f}"]
            cols += ["-" if culls is None else str(culls), _fmt(r_ms)]
            print("| " + " | ".join([*cols, f"{f_mem:.0f}", f"{r_mem:.0f}", f"{b_s:.1f}"]) + " |")
        print()
    if "tracer" in parts:
        print("## (c) the mesh tracer on the same rays (250 candidates x the cells)\n")
        print("| tracer | ms | ns per ray | equal to embreex |\n|---|---:|---:|---|")
        for name, ms, ns, same in bench_tracer(env, frames):
            print(f"| {name} | {ms:.1f} | {ns:.0f} | {'yes' if same else 'NO'} |")
        print()
    if "agreement" in parts:
        print("## (d) agreement with the reference (250 candidates per frame)\n")
        print("| map | frames | cells within 1 cm / 0.5 % | reference covers | "
              "Spearman of the cost (median, min) |\n|---|---:|---:|---:|---|")  # fmt: skip
        for a in bench_agreement(env, frames, args.quick):
            print(f"| {a.map} | {a.frames} | {100 * a.within:.2f} % | {100 * a.covered:.1f} % "
                  f"| {a.spearman_median:.5f}, {a.spearman_min:.5f} |")  # fmt: skip
        print()
    env.close()
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
