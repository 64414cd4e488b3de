"""``stereoloc``: thin command-line parsers over the library.

Commands (``stereoloc [--debug] COMMAND ...``; ``--debug`` may also follow the command)::

    stereoloc bench --suite NAME [--group PATTERN ...] [--out DIR] [--workers N]
                    [--executor local|ray] [--address A] [--retry-failed]
                    [--no-progress] [--dry-run] [--leaderboard DIR] [--no-replay]
                    [--cell-timeout SECONDS|none]
    stereoloc leaderboard RESULTS [--out DIR]
    stereoloc episode --scenario S --optimizer O --seed K [--frames N] [--budget B]
    stereoloc episode --scenario S --tracker T --seed K [--frames N]
                      [--set KEY=VALUE ...] [--json] [--gif PATH]
    stereoloc calibrate --scenario S --optimizer O [--budget B] [--seed K]
                        [--training-seed K] [--frames N] [--no-prune]
                        [--set KEY=VALUE ...] [--param KEY=VALUE ...] [--out FILE] [--json]
    stereoloc list [--json]
    stereoloc eval --gt FILE --est FILE [--format tum|kitti] [--align none|se3|sim3]
                   [--max-dt S] [--rpe-delta D] [--rpe-unit frames|m]
                   [--drift-lengths M,M,...] [--json]
    stereoloc export --scenario S --seed N --out DIR [--depth npy|png] [--frames N]
                     [--set KEY=VALUE ...] [--overwrite]
    stereoloc import-bag BAG --out DIR --left-image T --right-image T --left-info T
                         --right-info T --truth T [--truth-frames PARENT,CHILD]
                         --vehicle-T-camera V [--gnss T] [--imu T] [--odometry T] [...]

Exit codes: 0 success; 1 the run finished but some cells failed; 2 an error
stereoloc-gym reports (any :class:`~stereoloc_gym.errors.StereoLocError`: an unknown
suite, scenario or optimizer, a malformed file or argument, an output path that cannot
be written, an optimizer that failed), printed as one line
``stereoloc: error: <message>`` on stderr, with its traceback only under ``--debug``.
Any other exception is a bug and keeps its traceback.

Every path a command writes (``--out``, ``--gif``, ``--leaderboard``) is checked before
the work starts (:func:`~stereoloc_gym.config.outputs.check_output_path`).
"""

from __future__ import annotations

import argparse
import functools
import json
import math
import sys
import tomllib
import traceback
from collections.abc import Iterator, Sequence
from contextlib import contextmanager
from pathlib import Path
from typing import Any, Literal

from stereoloc_gym.errors import InvalidValueError, StereoLocError

EXIT_OK, EXIT_FAILED, EXIT_USAGE = 0, 1, 2


class UsageError(StereoLocError):
    """Bad input from the command line (exit code 2)."""


def _err(msg: str) -> None:
    print(f"stereoloc: error: {msg}", file=sys.stderr)


def _one_line(exc: BaseException) -> str:
    """An error's message on one line (its lines joined with ``"; "``), for ``_err``."""
    text = str(exc.args[0]) if isinstance(exc, KeyError) and len(exc.args) == 1 else str(exc)
    lines = [ln.strip() for ln in text.splitlines() if ln.strip()]
    return "; ".join(lines) or type(exc).__name__


def _output(
    path: str | Path, option: str, kind: Literal["file", "dir"], replace_in_parent: bool = False
) -> Path:
    """:func:`~stereoloc_gym.config.outputs.check_output_path` (raises ``OutputPathError``)."""
    from stereoloc_gym.config.outputs import check_output_path

    return check_output_path(path, option, kind=kind, replace_in_parent=replace_in_parent)


@contextmanager
def _writing(path: str | Path, option: str) -> Iterator[None]:
    """Turn an ``OSError`` while writing ``path`` into an ``OutputPathError`` naming it."""
    from stereoloc_gym.config.outputs import OutputPathError

    try:
        yield
    except OutputPathError:
        raise
    except OSError as exc:
        raise OutputPathError(
            f"{option} {str(path)!r}: cannot be written: {exc.strerror or exc}"
        ) from exc


# --------------------------------------------------------------------------- helpers


def parse_set(items: Sequence[str]) -> dict[str, Any]:
    """``["stereo.mode=noise_model", "tracker.budget=50"]`` -> flat ``a__b`` overrides.

    Values are TOML literals (``50``, ``false``, ``[[0.5, 10.0]]``, ``"text"``); anything
    that does not parse as one is taken as a string.
    """
    out: dict[str, Any] = {}
    for item in items:
        key, sep, raw = item.partition("=")
        key = key.strip()
        if not sep or not key:
            raise UsageError(f"--set {item!r}: expected KEY=VALUE (e.g. stereo.mode=noise_model)")
        try:
            value = tomllib.loads(f"v = {raw.strip()}")["v"]
        except tomllib.TOMLDecodeError:
            value = raw.strip()
        out[key.replace(".", "__")] = value
    return out


def _format_value(v: Any) -> str:
    if isinstance(v, bool) or v is None:
        return str(v)
    if isinstance(v, float):
        return "nan" if math.isnan(v) else f"{v:.4g}"
    return str(v)


def _print_table(pairs: Sequence[tuple[str, Any]]) -> None:
    width = max(len(k) for k, _ in pairs)
    for k, v in pairs:
        print(f"  {k:<{width}}  {_format_value(v)}")


# --------------------------------------------------------------------------- commands


def cmd_bench(args: argparse.Namespace) -> int:
    from stereoloc_gym.bench import runner as bench
    from stereoloc_gym.bench.results import read_results
    from stereoloc_gym.bench.suites import check_suite, load_suite, select_groups

    suite = load_suite(args.suite)
    if args.group:
        suite = select_groups(suite, args.group)
    out = Path(args.out) if args.out else bench.default_out_dir(suite)
    if not args.dry_run:
        _output(out, "--out" if args.out else "--out (default)", "dir")
        if args.leaderboard:
            _output(args.leaderboard, "--leaderboard", "dir")
    for problem in check_suite(suite):
        print(f"stereoloc: warning: {problem} (its cells will be recorded as failed)",
              file=sys.stderr)  # fmt: skip
    if args.dry_run:
        return _dry_run(suite, out)
    path = bench.run_suite(
        suite,
        out,
        workers=args.workers,
        executor=args.executor,
        address=args.address,
        progress=not args.no_progress,
        retry_failed=args.retry_failed,
        replay=not args.no_replay,
        cell_timeout_s=args.cell_timeout,
    )
    st = bench.last_run
    rows = read_results(path)
    failed_total = sum(r["status"] == "failed" for r in rows)
    print(
        f"bench {suite.name}: {st.computed} cells computed ({st.failed} failed), "
        f"{st.skipped} already done, {st.total} in the suite{_stale_text(st.stale)}; "
        f"{st.wall_time_s:.1f} s; results: {path}"
    )
    if args.leaderboard:
        rc = _leaderboard(path, Path(args.leaderboard))
        if rc:
            return rc
    if failed_total:
        print(f"stereoloc: {failed_total} failed cell(s) in {path} (see their 'error')",
              file=sys.stderr)  # fmt: skip
        return EXIT_FAILED
    return EXIT_OK


def _dry_run(suite: Any, out: Path) -> int:
    from stereoloc_gym.bench.runner import suite_state

    state = suite_state(suite, out)
    for c in state.cells:
        print(f"{state.status[c.cell_id]:<6}  {c.cell_id}")
    n = len(state.cells)
    print(f"{n} cells in suite {suite.name}: {state.todo} to run, {n - state.todo} done"
          f"{_stale_text(len(state.stale))}")  # fmt: skip
    return EXIT_OK


def _stale_text(n: int) -> str:
    """``"; N rows of other content kept, not used"`` (empty for 0)."""
    if not n:
        return ""
    return f"; {n} row{'s' if n != 1 else ''} of other content kept, not used"


def _leaderboard(results: Path, out_dir: Path) -> int:
    try:
        from stereoloc_gym.leaderboard.build import build_leaderboard
    except ImportError as exc:
        _err(f"the leaderboard is not available ({exc})")
        return EXIT_FAILED
    page = build_leaderboard(results, out_dir)
    print(f"leaderboard: {page if page is not None else out_dir}")
    return EXIT_OK


def cmd_leaderboard(args: argparse.Namespace) -> int:
    from stereoloc_gym.bench.results import RESULTS_FILE

    results = Path(args.results)
    if results.is_dir():
        results = results / RESULTS_FILE
    if not results.is_file():
        raise UsageError(f"results file {str(results)!r} does not exist")
    out = Path(args.out) if args.out else results.parent / "leaderboard"
    _output(out, "--out" if args.out else "--out (default)", "dir")
    return _leaderboard(results, out)


def _frame_grabber(env: Any) -> Any:
    """Wrap a StereoLoc-v0 env so that it renders an ``rgb_array`` frame after each step
    (``.frames``); :func:`~stereoloc_gym.envs.episode.run_episode` drives it unchanged."""
    import gymnasium as gym

    class FrameGrabber(gym.Wrapper):
        def __init__(self, inner: Any) -> None:
            super().__init__(inner)
            self.frames: list[Any] = []

        def step(self, action: Any) -> Any:
            out = self.env.step(action)
            frame = self.env.render()
            if frame is not None:
                self.frames.append(frame)
            return out

    return FrameGrabber(env)


def write_gif(path: str | Path, frames: Sequence[Any], fps: float = 10.0) -> Path:
    """Write ``rgb_array`` frames as an animated GIF (Pillow), whatever the file's suffix."""
    from PIL import Image

    if not frames:
        raise InvalidValueError("no frames to write")
    p = Path(path)
    p.parent.mkdir(parents=True, exist_ok=True)
    images = [Image.fromarray(f) for f in frames]
    images[0].save(p, format="GIF", save_all=True, append_images=images[1:],
                   duration=int(1000 / fps), loop=0)  # fmt: skip
    return p


def cmd_episode(args: argparse.Namespace) -> int:
    import gymnasium as gym

    import stereoloc_gym  # noqa: F401
    from stereoloc_gym.bench.names import check_optimizer_name
    from stereoloc_gym.config.loading import load_scenario
    from stereoloc_gym.envs.episode import run_episode

    overrides = parse_set(args.set or [])
    if args.frames is not None:
        overrides["episode_frames"] = args.frames
    if args.budget is not None:
        overrides["tracker__budget"] = args.budget
    load_scenario(args.scenario, **overrides)
    if args.tracker:
        from stereoloc_gym.trackers.registry import check_tracker_name

        check_tracker_name(args.tracker)
    else:
        check_optimizer_name(args.optimizer)
    if args.gif:
        _output(args.gif, "--gif", "file")
    render_mode = "rgb_array" if args.gif else None
    env = gym.make("stereoloc_gym:StereoLoc-v0", scenario=args.scenario,
                   render_mode=render_mode, **overrides)  # fmt: skip
    grab = _frame_grabber(env) if args.gif else None
    try:
        who = {"tracker": args.tracker} if args.tracker else {"optimizer": args.optimizer}
        result = run_episode(grab if grab is not None else env, seed=args.seed,
                             tracker_errors="raise", **who)  # fmt: skip
    finally:
        env.close()
    d = result.to_json_dict()
    d["diverged"] = bool(d.get("diverged"))
    if args.gif:
        assert grab is not None
        with _writing(args.gif, "--gif"):
            gif = write_gif(args.gif, grab.frames, fps=env.unwrapped.scenario.rate_hz)
        d["gif"] = str(gif)
    if args.json:
        from stereoloc_gym.bench.results import dumps_line

        sys.stdout.write(dumps_line(d))
        return EXIT_OK
    print(f"episode {d['scenario']} / {d['optimizer']} / seed {d['seed']}:")
    keys = ("frames_scheduled", "frames_tracked", "frames_missed", "recall_0.5m_5deg",
            "recall_0.25m_2deg", "recall_2m_10deg", "capped_mean_translation_m",
            "capped_median_translation_m", "capped_rmse_translation_m",
            "mean_rotation_deg_tracked", "mean_translation_m_bootstrap", "success",
            "first_divergence_frame", "divergences", "divergences_per_km",
            "drift_translation_pct", "drift_rotation_deg_per_100m", "mean_translation_m",
            "rmse_translation_m", "mean_rotation_deg", "ms_per_frame",
            "evaluations_per_frame", "stop_reason")  # fmt: skip
    _print_table([(k, d.get(k)) for k in keys])
    if args.gif:
        print(f"gif: {d['gif']}")
    return EXIT_OK


def cmd_calibrate(args: argparse.Namespace) -> int:
    import stereoloc_gym  # noqa: F401  (EGL before any GL import)
    from stereoloc_gym.bench.names import check_optimizer_name
    from stereoloc_gym.calibration.offline import (
        calibrate_scenario,
        task_json,
        write_calibration_file,
    )
    from stereoloc_gym.config.loading import load_scenario

    overrides = parse_set(args.set or [])
    scn = load_scenario(args.scenario, **overrides)
    check_optimizer_name(args.optimizer)
    params = {k.replace("__", "."): v for k, v in parse_set(args.param or []).items()}
    if args.out:
        _output(args.out, "--out", "file")
    try:
        res, task = calibrate_scenario(
            scn, args.optimizer, budget=args.budget, seed=args.seed,
            training_seed=args.training_seed, optimizer_params=params or None,
            frames=args.frames, prune=not args.no_prune,
        )  # fmt: skip
    except StereoLocError:
        raise
    except ValueError as exc:  # a built-in optimizer's parameter check (--param)
        raise UsageError(str(exc)) from exc
    d = {"scenario": scn.name, **res.to_json_dict(), "task": task_json(task)}
    if args.out:
        with _writing(args.out, "--out"):
            d["file"] = str(write_calibration_file(args.out, res, task))
    if args.json:
        from stereoloc_gym.bench.results import dumps_line

        sys.stdout.write(dumps_line(d))
        return EXIT_OK
    print(f"calibration {scn.name} / {res.optimizer} / seed {res.seed} "
          f"({len(task.frames)} training frames, pruned: {task.prune}):")  # fmt: skip
    keys = ("vehicle_T_camera_xyzrpy", "feature_space", "translation_mm", "rotation_deg",
            "guess_translation_mm", "guess_rotation_deg", "cost", "true_cost",
            "evaluations", "wall_time_s")  # fmt: skip
    _print_table([(k, d.get(k)) for k in keys])
    if args.out:
        print(f"written: {d['file']}")
    return EXIT_OK


def cmd_export(args: argparse.Namespace) -> int:
    import gymnasium as gym

    import stereoloc_gym  # noqa: F401
    from stereoloc_gym.config.loading import load_scenario
    from stereoloc_gym.envs.export import export_episode

    overrides = parse_set(args.set or [])
    if args.frames is not None:
        overrides["episode_frames"] = args.frames
    out = Path(args.out)
    if out.exists() and not args.overwrite:
        raise UsageError(f"{out} exists; pass --overwrite to replace it")
    _output(out, "--out", "dir", replace_in_parent=True)
    load_scenario(args.scenario, **overrides)
    env = gym.make("stereoloc_gym:StereoLoc-v0", scenario=args.scenario, **overrides)
    try:
        path = export_episode(env, args.seed, out, depth=args.depth, overwrite=args.overwrite)
    finally:
        env.close()
    print(path)
    return EXIT_OK


def cmd_import_bag(args: argparse.Namespace) -> int:
    from stereoloc_gym.recordings.bag_import import BagTopics, import_bag

    out = Path(args.out)
    if out.exists() and not args.overwrite:
        raise UsageError(f"{out} exists; pass --overwrite to replace it")
    _output(out, "--out", "dir", replace_in_parent=True)
    topics = BagTopics(
        left_image=args.left_image, right_image=args.right_image, left_info=args.left_info,
        right_info=args.right_info, truth=args.truth, truth_tf=args.truth_frames,
        gnss=args.gnss, imu=args.imu, odometry=args.odometry,
    )  # fmt: skip
    res = import_bag(
        args.bag, out, topics, vehicle_T_camera=args.vehicle_T_camera,
        pair_tolerance_s=args.pair_tolerance, max_gap_s=args.max_gap,
        geodetic_origin=args.geodetic_origin, gnss_sigma_m=args.gnss_sigma,
        max_depth_m=args.max_depth, camera_height_m=args.camera_height,
        overwrite=args.overwrite,
    )  # fmt: skip
    print(f"{res.path}: {res.frames} frames ({res.unpaired} left images without a right "
          f"partner, {res.outside_truth} pairs outside the ground truth dropped)")  # fmt: skip
    return EXIT_OK


def _numbers(text: str, counts: tuple[int, ...]) -> list[float]:
    try:
        vals = [float(v) for v in text.split(",")]
    except ValueError:
        vals = []
    if len(vals) not in counts or not all(math.isfinite(v) for v in vals):
        want = " or ".join(str(c) for c in counts)
        raise argparse.ArgumentTypeError(f"expected {want} comma-separated numbers, got {text!r}")
    return vals


def _vehicle_T_camera(text: str) -> Any:
    import numpy as np

    from stereoloc_gym.core.geometry import xyzrpy_to_matrix

    v = _numbers(text, (6, 16))
    if len(v) == 6:
        return xyzrpy_to_matrix([*v[:3], *np.radians(v[3:])])
    return np.asarray(v).reshape(4, 4)


def _geodetic(text: str) -> tuple[float, float, float]:
    lat, lon, alt = _numbers(text, (3,))
    return lat, lon, alt


def _frames_pair(text: str) -> tuple[str, str]:
    parent, sep, child = text.partition(",")
    if not sep or not parent.strip() or not child.strip():
        raise argparse.ArgumentTypeError(f"expected PARENT,CHILD frame ids, got {text!r}")
    return parent.strip(), child.strip()


def _positive_float(text: str) -> float:
    v = _numbers(text, (1,))[0]
    if not v > 0:
        raise argparse.ArgumentTypeError(f"expected a number > 0, got {text!r}")
    return v


def _lengths_m(text: str) -> tuple[float, ...]:
    try:
        vals = tuple(float(v) for v in text.split(",") if v.strip())
    except ValueError:
        raise argparse.ArgumentTypeError(
            f"expected comma-separated metres, e.g. 25,50,100, got {text!r}"
        ) from None
    if not vals or not all(math.isfinite(v) and v > 0 for v in vals):
        raise argparse.ArgumentTypeError(f"expected positive lengths in metres, got {text!r}")
    return vals


def cmd_eval(args: argparse.Namespace) -> int:
    from stereoloc_gym.evaluation.evaluate import evaluate_trajectories

    ev = evaluate_trajectories(
        args.gt,
        args.est,
        fmt=args.format,
        max_dt_s=args.max_dt,
        align=args.align,
        rpe_delta=args.rpe_delta,
        rpe_unit=args.rpe_unit,
        drift_lengths_m=args.drift_lengths,
    )
    d = ev.to_dict()
    if args.json:
        finite = {k: v for k, v in d.items() if not isinstance(v, float) or math.isfinite(v)}
        clean = {k: finite.get(k) for k in d}  # NaN (no value) as null
        print(json.dumps(clean, sort_keys=True, allow_nan=False))
        return EXIT_OK
    print(f"{d['est']} against {d['gt']} ({d['format']}; {d['frame']}; "
          f"alignment {d['alignment']}):")  # fmt: skip
    print(f"  poses: {d['matched_poses']} matched of {d['gt_poses']} true, "
          f"{d['est_poses']} estimated")  # fmt: skip
    stats = ("mean", "median", "rmse", "max", "std")
    w = max(len(s) for s in stats)
    print(f"  {'':<28}" + "".join(f"{s:>{w + 8}}" for s in stats))
    for key, label in (("ape_translation", "APE translation (m)"),
                       ("ape_rotation", "APE rotation (deg)"),
                       ("rpe_translation", "RPE translation (m)"),
                       ("rpe_rotation", "RPE rotation (deg)")):  # fmt: skip
        unit = "m" if key.endswith("translation") else "deg"
        vals = "".join(f"{_format_value(d[f'{key}_{s}_{unit}']):>{w + 8}}" for s in stats)
        print(f"  {label:<28}{vals}")
    print(f"  RPE: {d['rpe_pairs']} pairs, delta {d['rpe_delta']:g} {d['rpe_delta_unit']}")
    lengths = ", ".join(f"{v:g}" for v in d["drift_lengths_m"])
    print(f"  KITTI drift over {d['drift_segments']} segments of {lengths} m: "
          f"translation {_format_value(d['drift_translation_pct'])} %, "
          f"rotation {_format_value(d['drift_rotation_deg_per_100m'])} deg/100 m")  # fmt: skip
    return EXIT_OK


def cmd_list(args: argparse.Namespace) -> int:
    from stereoloc_gym import optimizers
    from stereoloc_gym.bench.suites import suite_names
    from stereoloc_gym.config.paths import scenario_names
    from stereoloc_gym.trackers.registry import available_trackers

    names = {
        "scenarios": scenario_names(),
        "suites": suite_names(),
        "optimizers": optimizers.available(),
        "optimizer_families": [f"{p}:<Name>" for p in optimizers.prefixes()],
        "trackers": available_trackers(),
    }
    if args.json:
        print(json.dumps(names))
        return EXIT_OK
    for title, items in names.items():
        print(f"{title.replace('_', ' ')}:")
        for n in items:
            print(f"  {n}")
    return EXIT_OK


# --------------------------------------------------------------------------- parser


def _positive_int(text: str) -> int:
    try:
        v = int(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected an integer, got {text!r}") from None
    if v < 1:
        raise argparse.ArgumentTypeError(f"expected an integer >= 1, got {v}")
    return v


def _cell_timeout(text: str) -> float | None:
    if text.strip().lower() == "none":
        return None
    try:
        v = float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected seconds >= 0 or 'none', got {text!r}") from None
    if not (math.isfinite(v) and v >= 0):
        raise argparse.ArgumentTypeError(f"expected seconds >= 0 or 'none', got {text!r}")
    return v or None


def _bench_timeout_default() -> float:
    from stereoloc_gym.bench.executors import DEFAULT_CELL_TIMEOUT_S

    return DEFAULT_CELL_TIMEOUT_S


_DEBUG_HELP = "on an error, print its traceback too (not only the one-line message)"


def build_parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(
        prog="stereoloc",
        description="Stereo-camera vehicle localization benchmark (stereoloc-gym).",
    )
    p.add_argument("--debug", action="store_true", help=_DEBUG_HELP)
    # --debug after the command too; SUPPRESS keeps a subparser from resetting it
    common = argparse.ArgumentParser(add_help=False)
    common.add_argument("--debug", action="store_true", default=argparse.SUPPRESS,
                        help=_DEBUG_HELP)  # fmt: skip
    sub = p.add_subparsers(dest="command", required=True, metavar="COMMAND")
    add_parser = functools.partial(sub.add_parser, parents=[common])

    b = add_parser("bench", help="run a benchmark suite (resumable)")
    b.add_argument("--suite", required=True, help="shipped suite name or path to a .toml")
    b.add_argument("--group", action="append", metavar="PATTERN",
                   help="only the groups whose name matches (fnmatch; repeatable)")  # fmt: skip
    b.add_argument("--out", help="output directory (default runs/<suite>)")
    b.add_argument("--workers", type=_positive_int, default=1, help="parallel cells")
    b.add_argument("--executor", choices=("local", "ray"), default="local")
    b.add_argument("--address", help="ray cluster address (with --executor ray)")
    b.add_argument("--retry-failed", action="store_true", help="rerun failed cells")
    b.add_argument("--no-progress", action="store_true", help="no progress bar")
    b.add_argument("--dry-run", action="store_true", help="list the cells and their state")
    b.add_argument("--leaderboard", metavar="DIR", help="build the leaderboard in DIR after")
    b.add_argument("--no-replay", action="store_true",
                   help="render every cell live (default: render each scenario and seed once "
                   "into OUT/.replay and replay it for every optimizer)")  # fmt: skip
    b.add_argument("--cell-timeout", type=_cell_timeout, metavar="SECONDS",
                   default=_bench_timeout_default(),
                   help="kill a cell running longer and record it failed ('timed out after "
                   "S s'), then go on; 0 or 'none': no limit (default %(default)g s; the "
                   "slowest shipped cells should take ~15 min on an idle core); counted "
                   "from when a worker picks the cell up, with --executor ray from the "
                   "task's submission")  # fmt: skip
    b.set_defaults(func=cmd_bench)

    lb = add_parser("leaderboard", help="build the leaderboard page from results")
    lb.add_argument("results", help="results.jsonl (or the directory holding it)")
    lb.add_argument("--out", help="output directory (default: <results dir>/leaderboard)")
    lb.set_defaults(func=cmd_leaderboard)

    e = add_parser("episode", help="run one tracked episode and print its metrics")
    e.add_argument("--scenario", required=True)
    who = e.add_mutually_exclusive_group(required=True)
    who.add_argument("--optimizer", help="the depth tracker with this optimizer")
    who.add_argument("--tracker", help="a tracker by name (stereoloc list: trackers)")
    e.add_argument("--seed", type=int, default=0)
    e.add_argument("--frames", type=_positive_int, help="episode_frames override")
    e.add_argument("--budget", type=_positive_int, help="tracker.budget override")
    e.add_argument("--set", action="append", metavar="KEY=VALUE",
                   help="scenario override, e.g. stereo.mode=noise_model (repeatable)")  # fmt: skip
    e.add_argument("--json", action="store_true", help="one JSON object on stdout")
    e.add_argument("--gif", metavar="PATH", help="write the rendered frames as a GIF")
    e.set_defaults(func=cmd_episode)

    c = add_parser("calibrate", help="estimate vehicle_T_camera from a training set")
    c.add_argument("--scenario", required=True)
    c.add_argument("--optimizer", required=True)
    c.add_argument(
        "--budget",
        type=_positive_int,
        default=500,
        help="evaluations of the summed cost (default 500 = 5 particles x 100)",
    )
    c.add_argument("--seed", type=int, default=0, help="the optimizer's seed (trial)")
    c.add_argument(
        "--training-seed",
        type=int,
        default=0,
        help="seed of the training set: episode, frames and guess (default 0)",
    )
    c.add_argument("--frames", type=_positive_int, default=15, help="training frames")
    c.add_argument("--no-prune", action="store_true", help="do not prune the depth maps")
    c.add_argument(
        "--set",
        action="append",
        metavar="KEY=VALUE",
        help="scenario override, e.g. stereo.mode=noise_model (repeatable)",
    )
    c.add_argument(
        "--param",
        action="append",
        metavar="KEY=VALUE",
        help="optimizer parameter, e.g. w_max=0.5 (repeatable)",
    )
    c.add_argument(
        "--out",
        metavar="FILE",
        help="write the estimate as JSON (for the scenario key rig.calibration_file)",
    )
    c.add_argument("--json", action="store_true", help="one JSON object on stdout")
    c.set_defaults(func=cmd_calibrate)
    x = add_parser("export", help="write one episode as a native log (for replay)")
    x.add_argument("--scenario", required=True)
    x.add_argument("--seed", type=int, default=0)
    x.add_argument("--out", required=True, help="log directory to create")
    x.add_argument("--depth", choices=("npy", "png"), default="npy",
                   help="depth encoding: float32 metres (exact) or uint16 millimetres")  # fmt: skip
    x.add_argument("--frames", type=_positive_int, help="episode_frames override")
    x.add_argument("--set", action="append", metavar="KEY=VALUE",
                   help="scenario override, e.g. stereo.mode=noise_model (repeatable)")  # fmt: skip
    x.add_argument("--overwrite", action="store_true", help="replace an existing DIR")
    x.set_defaults(func=cmd_export)

    ib = add_parser("import-bag", help="convert a ROS 1/ROS 2/MCAP bag into a native log")
    ib.add_argument("bag", help="a ROS 1 .bag, a ROS 2 bag directory, a .db3 or .mcap file")
    ib.add_argument("--out", required=True, help="log directory to create")
    for flag, what in (("--left-image", "left rectified Image or CompressedImage"),
                       ("--right-image", "right rectified Image or CompressedImage"),
                       ("--left-info", "left CameraInfo"), ("--right-info", "right CameraInfo"),
                       ("--truth", "ground truth: PoseStamped, Odometry or tf")):  # fmt: skip
        ib.add_argument(flag, required=True, metavar="TOPIC", help=f"{what} topic")
    ib.add_argument("--truth-frames", type=_frames_pair, metavar="PARENT,CHILD",
                    help="the tf edge world -> vehicle (with a tf --truth topic)")  # fmt: skip
    ib.add_argument("--vehicle-T-camera", type=_vehicle_T_camera, required=True, metavar="V",
                    help="the left camera's optical frame in the vehicle frame: "
                    "x,y,z,roll,pitch,yaw (m, deg) or 16 numbers of the 4x4, "
                    "row-major")  # fmt: skip
    ib.add_argument("--gnss", metavar="TOPIC", help="NavSatFix topic")
    ib.add_argument("--imu", metavar="TOPIC", help="Imu topic (yaw rate, GNSS attitude)")
    ib.add_argument("--odometry", metavar="TOPIC", help="Odometry topic (speed, yaw rate)")
    ib.add_argument("--geodetic-origin", type=_geodetic, metavar="LAT,LON,ALT",
                    help="the world frame's origin (default: the first valid fix)")  # fmt: skip
    ib.add_argument("--gnss-sigma", type=_positive_float, metavar="M",
                    help="GNSS 1-sigma, m (default: from each fix's covariance)")  # fmt: skip
    ib.add_argument("--pair-tolerance", type=_positive_float, default=0.005, metavar="S",
                    help="left/right stamp tolerance, s (default 0.005)")  # fmt: skip
    ib.add_argument("--max-gap", type=_positive_float, default=1.0, metavar="S",
                    help="longest truth/odometry gap to interpolate over, s "
                    "(default 1)")  # fmt: skip
    ib.add_argument("--max-depth", type=_positive_float, default=80.0, metavar="M",
                    help="rig max_depth_m (default 80)")  # fmt: skip
    ib.add_argument("--camera-height", type=_positive_float, default=1.6, metavar="M",
                    help="rig camera_height_m (default 1.6)")  # fmt: skip
    ib.add_argument("--overwrite", action="store_true", help="replace an existing DIR")
    ib.set_defaults(func=cmd_import_bag)

    ev = add_parser("eval", help="score a trajectory file against a ground-truth file")
    ev.add_argument("--gt", required=True, metavar="FILE", help="ground-truth trajectory")
    ev.add_argument("--est", required=True, metavar="FILE", help="estimated trajectory")
    ev.add_argument("--format", choices=("tum", "kitti"), default="tum",
                    help="tum: matched by time stamp; kitti: poses matched by line")  # fmt: skip
    ev.add_argument("--align", choices=("none", "se3", "sim3"), default="none",
                    help="Umeyama alignment of the estimate first (default none: poses "
                    "scored as given, as the benchmark does)")  # fmt: skip
    ev.add_argument("--max-dt", type=float, default=0.01, metavar="S",
                    help="TUM time-stamp association tolerance, s (default 0.01)")  # fmt: skip
    ev.add_argument("--rpe-delta", type=float, default=1.0,
                    help="RPE pair spacing (default 1)")  # fmt: skip
    ev.add_argument("--rpe-unit", choices=("frames", "m"), default="frames",
                    help="RPE spacing unit: frames or metres of path (default frames)")  # fmt: skip
    ev.add_argument("--drift-lengths", type=_lengths_m, default=(100.0, 200.0, 300.0, 400.0,
                    500.0, 600.0, 700.0, 800.0), metavar="M,M,...",
                    help="KITTI drift segment lengths, m (default 100,...,800, the "
                    "devkit's; short episodes need shorter, e.g. 25,50,100)")  # fmt: skip
    ev.add_argument("--json", action="store_true", help="one JSON object on stdout")
    ev.set_defaults(func=cmd_eval)

    ls = add_parser("list", help="list scenarios, suites and optimizers")
    ls.add_argument("--json", action="store_true")
    ls.set_defaults(func=cmd_list)
    return p


def main(argv: Sequence[str] | None = None) -> int:
    """Entry point of ``stereoloc``; returns the exit code.

    A :class:`~stereoloc_gym.errors.StereoLocError` is printed as one line
    ``stereoloc: error: <message>`` on stderr (after its traceback with ``--debug``) and
    gives :data:`EXIT_USAGE`; any other exception propagates with its traceback.
    """
    parser = build_parser()
    args = parser.parse_args(argv)
    try:
        return int(args.func(args))
    except StereoLocError as exc:
        if args.debug:
            traceback.print_exception(exc, file=sys.stderr)
        _err(_one_line(exc))
        return EXIT_USAGE
    except KeyboardInterrupt:
        _err("interrupted")
        return 130


if __name__ == "__main__":
    sys.exit(main())
