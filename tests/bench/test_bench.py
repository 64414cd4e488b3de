"""Bench: suite schema, shipped suites, cells, pool/inline/ray runs, failures, resume."""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest

from stereoloc_gym.bench import runner as bench
from stereoloc_gym.bench import suites
from stereoloc_gym.bench.content import keyed_cells
from stereoloc_gym.bench.results import read_results, read_steps, read_tum, trajectory_paths
from stereoloc_gym.bench.runner import run_suite
from stereoloc_gym.bench.suites import SuiteError, check_suite, load_suite, make_cell_id
from stereoloc_gym.config.loading import load_scenario

REPO = Path(__file__).resolve().parents[2]

#: a tiny, fast configuration: 8 frames (3 bootstrap), noise-model stereo, small city.
TINY_OVERRIDES = """
[overrides]
episode_frames = 8
divergence_m = 1000.0
stereo__mode = "noise_model"
outages.intervals_s = [[0.25, 100.0]]
tracker.bootstrap_frames = 3
tracker.budget = 20
world.city.blocks_x = 2
world.city.blocks_y = 2
clutter.moving_cars = 0
clutter.pedestrians = 0
"""

#: metrics that are wall-clock measurements, not results.
TIMING_KEYS = {"ms_per_frame"}


def tiny_suite(tmp_path: Path, seeds=(0, 1), optimizers=("pso", "mpml"), extra="") -> Path:
    text = (
        'name = "tiny"\ndescription = "test"\n'
        f"seeds = {list(seeds)}\noptimizers = {list(optimizers)!r}\n".replace("'", '"')
        + TINY_OVERRIDES
        + '\n[[groups]]\nname = "g"\ntable = "tiny"\nscenario = "urban_grid"\n'
        + extra
    )
    p = tmp_path / "tiny.toml"
    p.write_text(text)
    return p


def _results(out: Path) -> list[dict]:
    return read_results(out / "results.jsonl")


def _metrics(row: dict) -> dict:
    return {k: v for k, v in row["summary"].items() if k not in TIMING_KEYS}


# --------------------------------------------------------------------------- schema


def _write(tmp_path: Path, text: str) -> Path:
    p = tmp_path / "s.toml"
    p.write_text(text)
    return p


GOOD = 'name = "x"\nseeds = [0]\noptimizers = ["pso"]\n[[groups]]\nscenario = "urban_grid"\n'


@pytest.mark.parametrize(
    ("text", "key"),
    [
        ("colour = 1\n" + GOOD, "'colour'"),
        (GOOD.replace("seeds = [0]", 'seeds = "0"'), "seeds"),
        (GOOD.replace("seeds = [0]", "seeds = [true]"), "seeds"),
        (GOOD.replace('optimizers = ["pso"]', "optimizers = [1]"), "optimizers"),
        (GOOD + "tabel = 'x'\n", "'groups[0].tabel'"),
        (GOOD + "table = 3\n", "groups[0].table"),
        (GOOD + "overrides = 3\n", "groups[0].overrides"),
        (GOOD + "seeds = [1, 1]\n", "groups[0].seeds"),
        (GOOD.replace('scenario = "urban_grid"', 'dataset = "d"'), "'scenario'"),
        ('seeds = [0]\n[[groups]]\nscenario = "urban_grid"\n', "'name'"),
        ('name = "x"\n[[groups]]\nscenario = "urban_grid"\n', "groups[0].seeds"),
        (GOOD + 'name = "bad name"\n', "groups[0].name"),
        (GOOD + '[[groups]]\nscenario = "urban_grid"\n', "same cell"),
        ("name = \n", "not valid TOML"),
    ],
)
def test_schema_errors_name_file_and_key(tmp_path, text, key):
    p = _write(tmp_path, text)
    with pytest.raises(SuiteError) as ei:
        load_suite(p)
    msg = str(ei.value)
    assert str(p) in msg
    assert key in msg


def test_unknown_suite_lists_shipped():
    with pytest.raises(SuiteError, match="unknown suite 'nope'.*quick"):
        load_suite("nope")


def test_overrides_flat_and_nested_agree(tmp_path):
    a = _write(tmp_path, GOOD + "[groups.overrides]\nstereo.prune = false\nepisode_frames = 9\n")
    ca = load_suite(a).cells()
    b = tmp_path / "b.toml"
    b.write_text(GOOD + "[groups.overrides]\nstereo__prune = false\nepisode_frames = 9\n")
    cb = load_suite(b).cells()
    assert ca[0].overrides == cb[0].overrides == {"stereo": {"prune": False}, "episode_frames": 9}
    assert ca[0].cell_id == cb[0].cell_id


def test_cell_ids_stable_and_distinct():
    a = make_cell_id("t3", "urban_grid", "ng:CMA", 2, {"a": 1, "b": {"c": 2}})
    b = make_cell_id("t3", "urban_grid", "ng:CMA", 2, {"b": {"c": 2}, "a": 1})
    assert a == b  # key order does not matter
    assert a.startswith("t3.urban_grid.ng-CMA.s2.") and len(a.rsplit(".", 1)[1]) == 8
    assert make_cell_id("t3", "urban_grid", "ng:CMA", 2, {"a": 2, "b": {"c": 2}}) != a
    assert make_cell_id("t3", "urban_grid", "ng:CMA", 3, {"a": 1, "b": {"c": 2}}) != a
    assert make_cell_id("t4", "urban_grid", "ng:CMA", 2, {"a": 1, "b": {"c": 2}}) != a
    assert make_cell_id("g", "some/dir/x.toml", "pso", 0, {}).startswith("g.x.pso.s0.")


def test_scenario_path_relative_to_suite_file(tmp_path):
    from stereoloc_gym.config.paths import resolve_scenario_path

    (tmp_path / "scn").mkdir()
    (tmp_path / "scn" / "mine.toml").write_text(resolve_scenario_path("urban_grid").read_text())
    p = _write(tmp_path, GOOD.replace('"urban_grid"', '"scn/mine.toml"'))
    s = load_suite(p)
    (c,) = s.cells()
    assert c.scenario == "scn/mine.toml" and c.cell_id.startswith("main.mine.pso.s0.")
    assert Path(c.scenario_ref) == tmp_path / "scn" / "mine.toml"
    assert check_suite(s) == []


# --------------------------------------------------------------------------- shipped


def test_shipped_suites_load_expand_and_check():
    shipped = ("quick", "paper", "stress", "full", "real", "conditions")
    assert set(shipped) <= set(suites.suite_names())
    for name in shipped:
        s = load_suite(name)
        cells = s.cells()
        assert cells and len({c.cell_id for c in cells}) == len(cells)
        assert check_suite(s) == [], name  # overrides valid, optimizers known


def test_quick_suite_shape():
    """The README's main benchmark: >= 10 seeds of >= 100 frames, the seed paper's
    optimizers, the whole-approach trackers and the baselines, with a turn and a GNSS
    outage that ends inside the episode."""
    from stereoloc_gym import optimizers
    from stereoloc_gym.tracking.baselines import BASELINE_TRACKERS

    cells = load_suite("quick").cells()
    paper = {"pso", "mpml", "pf", "apf"}
    assert paper <= set(optimizers.available())
    whole = {"citygps", "citymodel_vision", "citymodel_laser", "imm_ukf"}
    want = paper | whole | set(BASELINE_TRACKERS) | {"random", "cma"}
    assert {c.optimizer for c in cells} == want
    assert {c.scenario for c in cells} == {"urban_grid"}
    assert len({c.seed for c in cells}) >= 10
    o = cells[0].overrides
    assert o["episode_frames"] >= 100
    assert o["tracker"]["budget"] == 250  # the seed paper's per-frame budget
    ((start, end),) = o["outages"]["intervals_s"]
    assert start < end < o["episode_frames"] / 10.0  # GNSS comes back before the end


def test_quick_suite_seeds_turn():
    """Every quick seed's route turns by about 90 degrees within the episode."""
    import gymnasium as gym

    from stereoloc_gym.core.geometry import matrix_to_xyzrpy

    cells = load_suite("quick").cells()
    o = cells[0].overrides
    env = gym.make("stereoloc_gym:StereoLoc-v0", scenario="urban_grid",
                   episode_frames=o["episode_frames"], stereo__mode="noise_model")  # fmt: skip
    try:
        for seed in sorted({c.seed for c in cells}):
            env.reset(seed=seed)
            T = env.unwrapped.source.true_trajectory()
            yaw = np.unwrap([matrix_to_xyzrpy(t)[5] for t in T])
            assert abs(np.degrees(yaw[-1] - yaw[0])) > 80, seed
    finally:
        env.close()


def test_conditions_suite_pairs_with_quick():
    """Each conditions group is quick's setting with one thing changed, on quick's seeds,
    so its rows pair seed by seed with the quick leaderboard's."""
    quick, cond = load_suite("quick"), load_suite("conditions")
    q = quick.cells()[0].overrides
    by_group = {}
    for c in cond.cells():
        by_group.setdefault(c.group, []).append(c)
    want = {
        "texture_poor": {"world"},
        "clutter": {"clutter"},
        "sgbm": {"stereo"},
        "texture_poor_sgbm": {"stereo", "world"},
    }
    assert set(by_group) == set(want)
    for name, cells in by_group.items():
        assert {c.seed for c in cells} <= {c.seed for c in quick.cells()}
        assert {c.optimizer for c in cells} <= {c.optimizer for c in quick.cells()}
        o = cells[0].overrides
        assert {k for k in o if o[k] != q.get(k)} == want[name], name
        if "world" in want[name]:
            assert o["world"] == {"city": {"texture_contrast": 0.15}}


def test_paper_suite_shape():
    s = load_suite("paper")
    cells = s.cells()
    tags = {t for c in cells for t in c.tables}
    assert tags == {"table1", "table2", "table3", "table4", "table5", "table6",
                    "calibration", "tracking_calib", "ablation"}  # fmt: skip
    assert {c.seed for c in cells if "tracking_calib" not in c.tables} == {0, 1, 2}
    # Tables 1 and 2: PSO vs GA vs SA calibration, same budget and limits, pruned/unpruned
    cal = [c for c in cells if c.task == "calibration"]
    t1 = [c for c in cal if "table1" in c.tables]
    assert {c.optimizer for c in t1} == {"pso", "ga", "sa"}
    assert {c.seed for c in t1} == {0, 1, 2}
    assert all(c.overrides["stereo"]["prune"] for c in t1)
    assert {c.calibration["budget"] for c in cal} == {500}
    assert {c.calibration["frames"] for c in cal} == {15}
    assert len({json.dumps(c.calibration, sort_keys=True) for c in cal}) == 1
    assert {c.optimizer_params.get("w_max") for c in cal if c.optimizer == "pso"} == {0.5}
    t2c = [c for c in cal if "table2" in c.tables]
    assert {(c.optimizer, c.overrides["stereo"]["prune"]) for c in t2c} == {
        (o, p) for o in ("pso", "ga", "sa") for p in (True, False)
    }
    # tracking with the true vs calibrated vehicle_T_camera
    tc = [c for c in cells if "tracking_calib" in c.tables]
    tvc = {tuple(c.overrides.get("rig", {}).get("tracker_vehicle_T_camera", ())) for c in tc}
    assert len(tvc) == 5 and () in tvc
    assert {c.seed for c in tc} == set(range(6))
    cells = [c for c in cells if c.task == "tracking" and "tracking_calib" not in c.tables]

    def seqs(table: str) -> dict[str, set]:
        out: dict[str, set] = {}
        for c in cells:
            if table in c.tables:
                key = (c.overrides["world"]["seed"], c.overrides["route"]["seed"])
                out.setdefault(c.dataset, set()).add((key, c.overrides["episode_frames"]))
        return out

    for table in ("table3", "table5"):
        d = seqs(table)
        assert {k: len(v) for k, v in d.items()} == {"D1": 4, "D2": 5, "D3": 3}
        assert {f for _, f in d["D1"]} == {300}
        assert {f for _, f in d["D2"]} == {1200} and {f for _, f in d["D3"]} == {1200}
    # tables 3, 5 and 6 are the same runs: every method once per (sequence, trial)
    both = {"mpml", "mpml_paper", "pf", "apf", "spsl"}
    assert {c.optimizer for c in cells if "table3" in c.tables} == both
    assert all({"table5", "table6"} <= set(c.tables) for c in cells if "table3" in c.tables)
    assert all(c.overrides["cost"]["backend"] == "fast" for c in cells)  # tracking tables
    # the ablations, on D1's sequences (and ours with 25 particles on D2, D3 and
    # missing_gps): PF/APF without odometry; mpml_paper with it; both MPMLs with 25
    # particles; ours at 4x the budget; MPML and PF on exact depth
    ab = [c for c in cells if "ablation" in c.tables]
    assert {c.dataset for c in ab} == {"D1", "D2", "D3", "missing_gps"}
    for ds in ("D2", "D3"):  # on every sequence of Table 3, with its sensor content
        t3 = {(c.group.removeprefix("t3-"), c.seed): c for c in cells
              if "table3" in c.tables and c.dataset == ds and c.optimizer == "mpml"}  # fmt: skip
        tail = "-mpml-25-particles"
        wide_ds = {(c.group.removeprefix("ab-").removesuffix(tail), c.seed): c
                   for c in ab if c.dataset == ds and c.group.endswith(tail)}  # fmt: skip
        assert wide_ds.keys() == t3.keys()
        for k, c in wide_ds.items():
            assert c.overrides == t3[k].overrides
    # D3 with the default yaw box of 30 deg/s instead of urban_canyon's 45: PF and our
    # 25-particle MPML, otherwise Table 3's cells (the same sensor content, so the same
    # replays)
    assert load_scenario("urban_canyon").tracker.max_yaw_rate_dps == 45.0
    yaw = [c for c in ab if c.overrides["tracker"].get("max_yaw_rate_dps") is not None]
    assert {c.dataset for c in yaw} == {"D3"} and len(yaw) == 3 * 3 * 2
    assert {c.overrides["tracker"]["max_yaw_rate_dps"] for c in yaw} == {30.0}
    t3_d3 = {(c.overrides["world"]["seed"], c.seed): c for c in cells
             if "table3" in c.tables and c.dataset == "D3"}  # fmt: skip
    for c in yaw:
        ref = t3_d3[(c.overrides["world"]["seed"], c.seed)].overrides
        assert {k: v for k, v in c.overrides.items() if k != "tracker"} == {
            k: v for k, v in ref.items() if k != "tracker"
        }
    assert {(c.optimizer, json.dumps(c.optimizer_params, sort_keys=True)) for c in yaw} == {
        ("pf", "{}"), ("mpml", '{"particles_predicted": 10, "particles_previous": 15}')
    }
    d1 = [c for c in ab if c.dataset == "D1"]
    assert {((c.overrides["world"]["seed"], c.overrides["route"]["seed"]),
             c.overrides["episode_frames"]) for c in d1} == seqs("table3")["D1"]  # fmt: skip
    wide = '{"particles_predicted": 10, "particles_previous": 15}'

    def variant(c) -> tuple:
        params = json.dumps(c.optimizer_params, sort_keys=True)
        stereo = c.overrides.get("stereo", {}).get("mode")
        mapk = c.overrides.get("map", {}).get("kind")
        splat = c.overrides["cost"].get("point_size_px")
        return (c.dataset, c.optimizer, params, c.overrides["tracker"].get("budget"), stereo,
                mapk, splat)  # fmt: skip

    assert {variant(c) for c in ab} == {
        ("D1", "pf", '{"motion_model": "random_walk"}', None, None, None, None),
        ("D1", "apf", '{"motion_model": "random_walk"}', None, None, None, None),
        ("D1", "mpml_paper", '{"prediction": "odometry"}', None, None, None, None),
        ("D1", "mpml", wide, None, None, None, None),
        ("D1", "mpml_paper", wide, None, None, None, None),
        ("D1", "mpml", "{}", 1000, None, None, None),
        ("D1", "mpml", "{}", None, "noise_model", None, None),
        ("D1", "pf", "{}", None, "noise_model", None, None),
        ("D1", "pf", "{}", None, None, "points", None),
        ("D1", "mpml", wide, None, None, "points", None),
        ("D1", "pf", "{}", None, None, "points", 1.0),
        ("D1", "mpml", wide, None, None, "points", 1.0),
        ("D2", "mpml", wide, None, None, None, None),
        ("D3", "mpml", wide, None, None, None, None),
        ("D3", "pf", "{}", None, None, None, None),
        ("missing_gps", "mpml", wide, None, None, None, None),
    }
    # the point-map cells: Table 3's D1 cells but for the prior map and its splat size
    # (3 px, the default, and 1 px), so the same replays
    t3_d1 = {(c.overrides["world"]["seed"], c.seed): c for c in cells
             if "table3" in c.tables and c.dataset == "D1"}  # fmt: skip
    pts = [c for c in ab if c.overrides.get("map", {}).get("kind") == "points"]
    assert len(pts) == 4 * 3 * 2 * 2
    sizes = [c.overrides["cost"].get("point_size_px", 3.0) for c in pts]
    assert (sizes.count(1.0), sizes.count(3.0)) == (24, 24)
    for c in pts:
        ref = t3_d1[(c.overrides["world"]["seed"], c.seed)].overrides
        mine = {k: v for k, v in c.overrides.items() if k != "map"}
        mine["cost"] = {k: v for k, v in mine["cost"].items() if k != "point_size_px"}
        assert mine == ref
    exact = [c for c in ab if c.overrides.get("stereo", {}).get("mode") == "noise_model"]
    assert {(c.overrides["stereo"]["noise_px"], c.overrides["stereo"]["dropout"])
            for c in exact} == {(0.0, 0.0)}  # fmt: skip
    t4 = [c for c in cells if "table4" in c.tables]
    assert {c.scenario for c in t4} == {"missing_gps"}
    assert {c.optimizer for c in t4} == {"mpml", "mpml_paper", "pf", "apf", "spsl"}
    o = t4[0].overrides
    assert o["outages"]["periodic_on_frames"] == o["outages"]["periodic_off_frames"] == 5
    assert o["tracker"]["bootstrap_frames"] == 5
    t2 = [c for c in cells if "table2" in c.tables]
    assert {c.overrides["stereo"]["prune"] for c in t2} == {True, False}
    assert {c.optimizer for c in t2} == {"mpml"}


def test_stress_suite_shape():
    cells = load_suite("stress").cells()
    assert {"urban_canyon", "tunnel", "dynamic_traffic", "urban_grid"} <= {
        c.scenario for c in cells
    }
    long = [c for c in cells if c.scenario == "urban_grid"]
    (t0, t1), *_ = long[0].overrides["outages"]["intervals_s"]
    assert t1 - t0 >= 60


# --------------------------------------------------------------------------- runs


@pytest.fixture(scope="module")
def pool_run(tmp_path_factory):
    """The tiny suite (2 optimizers x 2 seeds) run once with workers=2."""
    tmp = tmp_path_factory.mktemp("pool")
    suite = tiny_suite(tmp)
    out = tmp / "out"
    path = run_suite(suite, out, workers=2, progress=False)
    return suite, out, path, bench.last_run


def test_pool_run_writes_every_cell_once(pool_run):
    suite, out, path, stats = pool_run
    assert path == out / "results.jsonl"
    rows = _results(out)
    ids = [c.cell_id for c in keyed_cells(load_suite(suite).cells())]  # the rows' keys
    assert sorted(r["cell_id"] for r in rows) == sorted(ids)
    assert stats.computed == 4 and stats.failed == 0 and stats.skipped == 0
    steps = read_steps(out)
    assert set(steps) == set(ids)
    for r in rows:
        assert r["status"] == "ok" and r["error"] is None
        s = r["summary"]
        for k in ("mean_translation_m", "rmse_translation_m", "mean_rotation_deg",
                  "ms_per_frame", "evaluations_per_frame", "frames", "diverged"):  # fmt: skip
            assert k in s
        assert s["frames"] == 8 and len(steps[r["cell_id"]]) == 8
        assert set(r["versions"]) == {"stereoloc_gym", "numpy", "opencv", "pyrender", "python"}
        assert r["table"] == "tiny" and r["tables"] == ["tiny"] and r["suite"] == "tiny"
        est, gt = (read_tum(p) for p in trajectory_paths(out, r["cell_id"]))
        assert len(est) == len(gt) == 8
        assert (est.t_s == gt.t_s).all()
        err = ((est.xyz - gt.xyz) ** 2).sum(axis=1) ** 0.5
        trans = [rec["translation_m"] for rec in steps[r["cell_id"]]]
        assert max(abs(a - b) for a, b in zip(err, trans, strict=True)) < 1e-4


def test_rerun_computes_nothing(pool_run):
    suite, out, _, _ = pool_run
    before = (out / "results.jsonl").read_bytes()
    run_suite(suite, out, workers=2, progress=False)
    assert bench.last_run.computed == 0 and bench.last_run.skipped == 4
    assert (out / "results.jsonl").read_bytes() == before


def test_cli_bench_dry_run_and_leaderboard(pool_run, tmp_path, capsys):
    """`bench` on a finished directory computes nothing; --leaderboard builds the page."""
    from stereoloc_gym.cli import main

    suite, out, _, _ = pool_run
    before = (out / "results.jsonl").read_bytes()
    assert main(["bench", "--suite", str(suite), "--out", str(out), "--dry-run"]) == 0
    text = capsys.readouterr().out
    assert "4 cells in suite tiny: 0 to run, 4 done" in text
    pytest.importorskip("stereoloc_gym.leaderboard")
    lb = tmp_path / "lb"
    argv = ["bench", "--suite", str(suite), "--out", str(out), "--no-progress"]
    assert main([*argv, "--leaderboard", str(lb)]) == 0
    text = capsys.readouterr().out
    assert "0 cells computed (0 failed), 4 already done" in text
    assert f"leaderboard: {lb}" in text and (lb / "index.html").is_file()
    assert (out / "results.jsonl").read_bytes() == before


def test_broken_cells_are_recorded_and_the_rest_runs(tmp_path):
    extra = (
        '\n[[groups]]\nname = "badopt"\nscenario = "urban_grid"\noptimizers = ["no_such_opt"]\n'
        '\n[[groups]]\nname = "badover"\nscenario = "urban_grid"\n'
        "[groups.overrides]\nepisode_frames = 1\n"
        '\n[[groups]]\nname = "badscn"\nscenario = "no_such_scenario"\n'
    )
    suite = tiny_suite(tmp_path, seeds=(0,), optimizers=("pso",), extra=extra)
    problems = check_suite(load_suite(suite))
    assert len(problems) == 3
    out = tmp_path / "out"
    run_suite(suite, out, workers=1, progress=False)
    rows = {r["group"]: r for r in _results(out)}
    assert set(rows) == {"g", "badopt", "badover", "badscn"}
    assert rows["g"]["status"] == "ok"
    for g, needle in (("badopt", "no_such_opt"), ("badover", "episode_frames"),
                      ("badscn", "no_such_scenario")):  # fmt: skip
        assert rows[g]["status"] == "failed" and rows[g]["summary"] is None
        assert needle in rows[g]["error"].splitlines()[0]
        assert "Traceback" in rows[g]["error"]
    assert set(read_steps(out)) == {rows["g"]["cell_id"]}
    assert bench.last_run.failed == 3
    # failed cells are not retried unless asked; with retry they are replaced, not duplicated
    run_suite(suite, out, workers=1, progress=False, retry_failed=True)
    assert bench.last_run.computed == 3
    again = _results(out)
    assert len(again) == 4 and len({r["cell_id"] for r in again}) == 4
    # the CLI exits 1 while the directory holds failed cells
    from stereoloc_gym.cli import main

    assert main(["bench", "--suite", str(suite), "--out", str(out), "--no-progress"]) == 1


def _wait_for_rows(path: Path, n: int, proc: subprocess.Popen, timeout: float) -> None:
    t0 = time.monotonic()
    while time.monotonic() - t0 < timeout:
        if path.exists() and path.read_bytes().count(b"\n") >= n:
            return
        if proc.poll() is not None:
            pytest.fail(f"bench exited early ({proc.returncode}): {proc.stderr.read()}")
        time.sleep(0.05)
    pytest.fail(f"no results row after {timeout} s")


def test_resume_after_sigkill(tmp_path, pool_run):
    """Kill a CLI bench run after its first row; the rerun completes the rest exactly once."""
    suite = tiny_suite(tmp_path, seeds=(0, 1, 2))  # 6 cells; 4 shared with pool_run
    out = tmp_path / "out"
    cmd = [sys.executable, "-m", "stereoloc_gym.cli", "bench", "--suite", str(suite),
           "--out", str(out), "--workers", "1", "--no-progress"]  # fmt: skip
    proc = subprocess.Popen(
        cmd, cwd=REPO, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
        start_new_session=True,
    )  # fmt: skip
    try:
        _wait_for_rows(out / "results.jsonl", 1, proc, timeout=120)
    finally:
        if proc.poll() is None:
            os.killpg(proc.pid, signal.SIGKILL)
        proc.wait()
        proc.stdout.close()
        proc.stderr.close()
    assert proc.returncode == -signal.SIGKILL
    first = (out / "results.jsonl").read_bytes()
    complete = first[: first.rfind(b"\n") + 1]
    import warnings

    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        n_before = len(read_results(out))
    assert n_before >= 1

    res = subprocess.run(cmd, cwd=REPO, capture_output=True, text=True, timeout=300)
    assert res.returncode == 0, res.stderr
    assert f"{6 - n_before} cells computed (0 failed), {n_before} already done" in res.stdout
    after = (out / "results.jsonl").read_bytes()
    assert after.startswith(complete)  # finished rows byte-identical, not recomputed
    rows = _results(out)
    ids = [c.cell_id for c in keyed_cells(load_suite(suite).cells())]  # the rows' keys
    assert sorted(r["cell_id"] for r in rows) == sorted(ids)
    assert all(r["status"] == "ok" for r in rows)
    assert set(read_steps(out)) == set(ids)
    # determinism across processes and executors: the cells shared with the pool run
    # (same keys: same group, overrides, optimizer, seed, content) have identical metrics.
    pool = {r["cell_id"]: r for r in _results(pool_run[1])}
    shared = [r for r in rows if r["cell_id"] in pool]
    assert len(shared) == 4
    for r in shared:
        assert _metrics(r) == _metrics(pool[r["cell_id"]]), r["cell_id"]


def test_bad_executor_and_workers(tmp_path):
    suite = tiny_suite(tmp_path)
    with pytest.raises(bench.BenchError, match="executor"):
        run_suite(suite, tmp_path / "o", executor="dask", progress=False)
    with pytest.raises(bench.BenchError, match="workers"):
        run_suite(suite, tmp_path / "o", workers=0, progress=False)


@pytest.mark.slow
def test_same_suite_twice_identical(tmp_path, pool_run):
    suite, out, _, _ = pool_run
    out2 = tmp_path / "again"
    run_suite(suite, out2, workers=2, progress=False)
    a = {r["cell_id"]: _metrics(r) for r in _results(out)}
    b = {r["cell_id"]: _metrics(r) for r in _results(out2)}
    assert a == b
    assert read_steps(out).keys() == read_steps(out2).keys()


@pytest.mark.slow
def test_ray_executor_matches_local(tmp_path, pool_run):
    ray = pytest.importorskip("ray")
    suite, out, _, _ = pool_run
    ray.init(num_cpus=2, include_dashboard=False)
    try:
        out_ray = tmp_path / "ray"
        run_suite(suite, out_ray, executor="ray", progress=False)
    finally:
        ray.shutdown()
    rows = _results(out_ray)
    assert {r["executor"] for r in rows} == {"ray"}
    a = {r["cell_id"]: _metrics(r) for r in _results(out)}
    b = {r["cell_id"]: _metrics(r) for r in rows}
    assert a == b


# --------------------------------------------------------------------------- calibration

CALIB_GROUP = """
[[groups]]
name = "cal"
task = "calibration"
table = ["table1"]
scenario = "urban_grid"
optimizers = ["pso", "sa"]
seeds = [0, 1]
[groups.calibration]
frames = 2
budget = 20
training_seed = 3
[groups.overrides]
episode_frames = 120
outages.intervals_s = []
"""


@pytest.mark.parametrize(
    ("extra", "needle"),
    [
        ("task = 'calib'\n", "groups[0].task: 'calib' is not one of"),
        ("[groups.calibration]\nframes = 2\n", "only groups with task = 'calibration'"),
        ("task = 'calibration'\n[groups.calibration]\nframez = 2\n",
         "unknown key 'groups[0].calibration.framez'"),
        ("task = 'calibration'\n[groups.calibration]\nlimits = [1, 2]\n",
         "groups[0].calibration.limits"),
        ("task = 'calibration'\n[groups.calibration]\nbudget = true\n",
         "groups[0].calibration.budget"),
    ],
)  # fmt: skip
def test_calibration_group_schema_errors(tmp_path, extra, needle):
    p = _write(tmp_path, GOOD + extra)
    with pytest.raises(SuiteError) as ei:
        load_suite(p)
    assert needle in str(ei.value) and str(p) in str(ei.value)


def test_calibration_cell_ids_do_not_move_tracking_ids():
    assert make_cell_id("g", "urban_grid", "pso", 0, {"a": 1}, {}) == make_cell_id(
        "g", "urban_grid", "pso", 0, {"a": 1}, {}, None
    )
    assert make_cell_id("g", "urban_grid", "pso", 0, {}, {}, {"frames": 2}) != make_cell_id(
        "g", "urban_grid", "pso", 0, {}, {}, {"frames": 3}
    )


def test_select_groups(tmp_path):
    suite = load_suite(tiny_suite(tmp_path, seeds=(0,), optimizers=("pso",), extra=CALIB_GROUP))
    only = suites.select_groups(suite, ["ca*"])
    assert [g.name for g in only.groups] == ["cal"]
    ids = {c.cell_id for c in suite.cells()}
    assert {c.cell_id for c in only.cells()} <= ids
    with pytest.raises(SuiteError, match="no group matches 'nope'; groups: g, cal"):
        suites.select_groups(suite, ["nope"])


@pytest.mark.slow  # a calibration bench run
def test_calibration_cells_run_and_reach_the_leaderboard(tmp_path):
    from stereoloc_gym.leaderboard.build import build_leaderboard

    text = 'name = "cal"\nseeds = [0]\noptimizers = ["pso"]\n' + TINY_OVERRIDES + CALIB_GROUP
    suite = _write(tmp_path, text)
    out = tmp_path / "out"
    run_suite(suite, out, workers=1, progress=False)
    rows = _results(out)
    assert len(rows) == 4 and {r["status"] for r in rows} == {"ok"}, rows[0]["error"]
    for r in rows:
        s = r["summary"]
        assert r["task"] == "calibration" and r["calibration"]["budget"] == 20
        assert s["evaluations"] == 20 and s["frames"] == 2 and s["prune"] is True
        assert s["feature_space"] > 0 and s["translation_mm"] > 0 and s["rotation_deg"] > 0
        assert len(s["vehicle_T_camera_xyzrpy"]) == 6
    # the trials of the group share the training set; the optimizer seed changes the result
    assert len({tuple(r["summary"]["training_frames"]) for r in rows}) == 1
    pso = sorted((r for r in rows if r["optimizer"] == "pso"), key=lambda r: r["seed"])
    assert pso[0]["summary"]["cost"] != pso[1]["summary"]["cost"]
    assert not (out / "steps.jsonl").exists()  # no per-step records for calibration cells
    build_leaderboard(out / "results.jsonl", tmp_path / "lb", plots=False)
    readme = (tmp_path / "lb" / "README.md").read_text(encoding="utf-8")
    assert "## Calibration of vehicle_T_camera" in readme
    section = readme.split("## Calibration of vehicle_T_camera", 1)[1].split("\n## ", 1)[0]
    assert "| cal | yes | pso | 2 |" in section and "| cal | yes | sa | 2 |" in section
    assert "### Table 1" in readme and "0.62 ± 0.08" in readme
    assert "## urban_grid" not in readme  # calibration cells are no tracking group
