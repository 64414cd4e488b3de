"""Cells keyed by content: an edited scenario or named file is computed again, the old
rows kept and reported; log scenarios hash their log files."""

from __future__ import annotations

import json
import shutil
from pathlib import Path

import pytest

from stereoloc_gym.bench import runner as bench
from stereoloc_gym.bench.content import (
    base_cell_id,
    keyed_cells,
    path_digest,
    scenario_files,
    scenario_hash,
)
from stereoloc_gym.bench.results import read_results, read_steps, trajectory_paths
from stereoloc_gym.bench.runner import run_suite, suite_state
from stereoloc_gym.bench.suites import expand_cells, load_suite
from stereoloc_gym.config.loading import load_scenario
from stereoloc_gym.config.paths import resolve_scenario_path
from stereoloc_gym.config.schema import ScenarioError

OVERRIDES = """
[overrides]
episode_frames = 6
divergence_m = 1000.0
stereo.mode = "noise_model"
cost.backend = "fast"
outages.intervals_s = [[0.15, 100.0]]
tracker.bootstrap_frames = 2
tracker.budget = 10
world.city.blocks_x = 2
world.city.blocks_y = 2
clutter.moving_cars = 0
clutter.pedestrians = 0
"""

CALIBRATION = {"format": "stereoloc-calibration", "vehicle_T_camera_xyzrpy": [1.5, 0, 1.6, 0, 0, 0]}


def _with_calibration(scenario_toml: str, name: str) -> str:
    """The scenario text with ``rig.calibration_file = name``."""
    old = 'preset = "default"'
    assert old in scenario_toml
    return scenario_toml.replace(old, f'{old}\ncalibration_file = "{name}"', 1)


def _setup(tmp_path: Path) -> Path:
    """Two scenario copies (b names a calibration file) and a suite of one cell each."""
    src = resolve_scenario_path("urban_grid").read_text()
    (tmp_path / "a.toml").write_text(src)
    (tmp_path / "b.toml").write_text(_with_calibration(src, "calib.json"))
    (tmp_path / "calib.json").write_text(json.dumps(CALIBRATION))
    suite = tmp_path / "suite.toml"
    suite.write_text(
        'name = "content"\nseeds = [0]\noptimizers = ["pso"]\n'
        + OVERRIDES
        + '\n[[groups]]\nname = "a"\nscenario = "a.toml"\n'
        + '\n[[groups]]\nname = "b"\nscenario = "b.toml"\n'
    )
    return suite


def _edit(path: Path, old: str, new: str) -> None:
    text = path.read_text()
    assert old in text
    path.write_text(text.replace(old, new, 1))


@pytest.mark.slow  # three bench runs of real episodes: about 25 s
def test_edits_recompute_only_their_cells_and_keep_old_rows(tmp_path, capsys):
    from stereoloc_gym.cli import main

    suite = _setup(tmp_path)
    assert load_scenario(tmp_path / "b.toml").rig.calibration_file == "calib.json"
    out = tmp_path / "out"
    run_suite(suite, out, progress=False)
    first = {r["group"]: r for r in read_results(out)}
    assert bench.last_run.computed == 2 and bench.last_run.stale == 0
    assert all(r["status"] == "ok" for r in first.values())
    readable = {c.group: c.cell_id for c in expand_cells(load_suite(suite))}
    for g, r in first.items():
        assert r["base_id"] == base_cell_id(r) == readable[g]
        assert r["cell_id"] == f"{readable[g]}.{r['content_hash'][:8]}"
        assert len(r["scenario_hash"]) == len(r["content_hash"]) == 12
    run_suite(suite, out, progress=False)
    assert bench.last_run.computed == 0 and bench.last_run.skipped == 2

    # an edited scenario file: its cell is computed again, the other is not
    _edit(tmp_path / "a.toml", "sigma_m = 0.15", "sigma_m = 0.25")
    state = suite_state(load_suite(suite), out)
    assert state.todo == 1 and [r["cell_id"] for r in state.stale] == [first["a"]["cell_id"]]
    assert main(["bench", "--suite", str(suite), "--out", str(out), "--dry-run"]) == 0
    text = capsys.readouterr().out
    assert (
        "2 cells in suite content: 1 to run, 1 done; 1 row of other content kept, not used" in text
    )
    run_suite(suite, out, progress=False)
    st = bench.last_run
    assert (st.computed, st.skipped, st.stale) == (1, 1, 1)
    rows = read_results(out)
    assert len(rows) == 3 and first["a"] in rows and first["b"] in rows  # nothing lost
    (new_a,) = [r for r in rows if r["group"] == "a" and r["cell_id"] != first["a"]["cell_id"]]
    assert new_a["base_id"] == first["a"]["base_id"]
    assert new_a["scenario_hash"] != first["a"]["scenario_hash"]
    assert new_a["cell_id"] != first["a"]["cell_id"]
    steps = read_steps(out)
    assert {r["cell_id"] for r in rows} == set(steps)  # the old cell's records are kept
    for r in rows:
        assert all(p.is_file() for p in trajectory_paths(out, r["cell_id"]))

    # a file the scenario names (byte edit): only the cell of that scenario
    (tmp_path / "calib.json").write_text(json.dumps(CALIBRATION, indent=2))
    argv = ["bench", "--suite", str(suite), "--out", str(out), "--no-progress"]
    assert main(argv) == 0
    text = capsys.readouterr().out
    assert "1 cells computed (0 failed), 1 already done" in text
    assert "2 rows of other content kept, not used" in text
    rows = read_results(out)
    assert len(rows) == 4
    assert sorted(r["group"] for r in rows) == ["a", "a", "b", "b"]
    assert len({r["cell_id"] for r in rows}) == 4


def test_scenario_hash_covers_every_named_file(tmp_path):
    src = resolve_scenario_path("urban_grid").read_text()
    (tmp_path / "s.toml").write_text(_with_calibration(src, "c.json"))
    (tmp_path / "c.json").write_text(json.dumps(CALIBRATION))
    scn = load_scenario(tmp_path / "s.toml")
    assert scenario_files(scn) == {"rig.calibration_file": tmp_path / "c.json"}
    before = scenario_hash(scn)
    (tmp_path / "c.json").write_text(json.dumps(CALIBRATION) + "\n")
    assert scenario_hash(load_scenario(tmp_path / "s.toml")) != before


def test_log_scenarios_hash_their_log_files(tmp_path):
    shipped = resolve_scenario_path("kitti06_clip")
    scn = load_scenario(shipped)
    files = scenario_files(scn)
    assert {"log.path", "log.poses_file"} <= set(files) and files["log.path"].is_dir()
    # a copy with the same bytes elsewhere: the same hash; one changed image: another
    seq = Path("data/kitti_odometry/sequences/06")
    shutil.copytree(shipped.parent / seq, tmp_path / seq)
    shutil.copy(shipped, tmp_path / "clip.toml")
    copy = load_scenario(tmp_path / "clip.toml")
    assert scenario_hash(copy) == scenario_hash(scn)
    image = sorted((tmp_path / seq / "image_0").iterdir())[-1]
    before = path_digest(tmp_path / seq)
    data = bytearray(image.read_bytes())
    data[-1] ^= 0xFF
    image.write_bytes(bytes(data))
    assert path_digest(tmp_path / seq) != before
    assert scenario_hash(load_scenario(tmp_path / "clip.toml")) != scenario_hash(scn)


def test_unloadable_scenario_gets_a_key_that_follows_its_file(tmp_path):
    (tmp_path / "bad.toml").write_text('name = "bad"\nno_such_key = 1\n')
    suite = tmp_path / "suite.toml"
    suite.write_text('name = "s"\nseeds = [0]\noptimizers = ["pso"]\n'
                     '[[groups]]\nname = "g"\nscenario = "bad.toml"\n')  # fmt: skip
    with pytest.raises(ScenarioError, match="no_such_key"):
        load_scenario(tmp_path / "bad.toml")
    (one,) = keyed_cells(expand_cells(load_suite(suite)))
    (tmp_path / "bad.toml").write_text('name = "bad"\nno_such_key = 2\n')
    (two,) = keyed_cells(expand_cells(load_suite(suite)))
    assert one.base_id == two.base_id and one.cell_id != two.cell_id


def test_rows_of_old_results_files_are_stale_not_done(tmp_path):
    """Rows keyed by the readable id alone (written before content keys) are counted as
    of other content: the cells run again and the old rows stay."""
    suite = _setup(tmp_path)
    keyed = keyed_cells(expand_cells(load_suite(suite)))
    old = [{"cell_id": c.base_id, "status": "ok"} for c in keyed]
    current = [{"cell_id": keyed[0].cell_id, "base_id": keyed[0].base_id, "status": "ok"}]
    other_suite = [{"cell_id": "elsewhere.x.pso.s0.12345678", "status": "ok"}]
    assert bench.stale_rows(keyed, old + current + other_suite) == old
    out = tmp_path / "out"
    out.mkdir()
    (out / "results.jsonl").write_text("".join(json.dumps(r) + "\n" for r in old + current))
    state = suite_state(load_suite(suite), out)
    assert state.todo == 1 and state.stale == old
    assert state.status == {keyed[0].cell_id: "ok", keyed[1].cell_id: "todo"}


def test_fields_added_later_keep_the_keys_of_committed_rows():
    """A field added to the schema after results were committed (``NEW_FIELDS``) is left
    out of the hash at its default, so committed rows stay done; set, it is hashed."""

    from stereoloc_gym.bench.content import NEW_FIELDS, scenario_hash
    from stereoloc_gym.config.loading import load_scenario

    root = Path(__file__).resolve().parents[2]
    rows = [json.loads(x) for x in (root / "leaderboard/paper/results.jsonl").open()]
    row = next(r for r in rows if r["scenario"] == "missing_gps")  # Table 4, still done
    scn = load_scenario("missing_gps", **row["overrides"])
    assert scenario_hash(scn) == row["scenario_hash"]
    assert (("world", "city", "texture_contrast"), 1.0) in NEW_FIELDS
    poor = load_scenario(
        "missing_gps", **row["overrides"], world={"city": {"texture_contrast": 0.5}}
    )
    assert scenario_hash(poor) != row["scenario_hash"]


def test_rows_drawn_before_route_seed_took_effect_are_not_done():
    """The paper suite's committed rows of sequences with a ``route.seed`` computed while
    it was read by nothing (60 rows of Table 3 on D1) are kept but no longer match any
    cell's key; rows of scenarios without one (Table 4) keep their keys."""
    root = Path(__file__).resolve().parents[2]
    rows = read_results(root / "leaderboard/paper/results.jsonl")
    done = {r["cell_id"] for r in rows if r["status"] == "ok"}
    cells = keyed_cells(expand_cells(load_suite("paper")))
    t3_d1 = [c for c in cells if c.group.startswith("t3-D1-")]
    t4 = [c for c in cells if c.group == "t4-missing_gps"]
    keys = {c.cell_id for c in cells}
    base = {c.base_id for c in t3_d1}
    old = [r for r in rows if r["base_id"] in base and r["cell_id"] not in keys]
    assert len(t3_d1) == 60 and len(old) >= 60  # by readable id, none by key
    assert {r["base_id"] for r in old} == base
    assert t4 and all(c.cell_id in done for c in t4)
    assert all(c.overrides["route"]["seed"] for c in t3_d1)
    assert not any(c.overrides.get("route", {}).get("seed") for c in t4)


def test_rows_driven_on_the_old_road_profile_are_not_done():
    """The real suite's committed rows on the Delft city model were driven before its
    road heights were smoothed and bridged (:data:`ROAD_PROFILE`): kept, but no longer
    the key of any cell; the rows of the recorded logs keep theirs."""
    root = Path(__file__).resolve().parents[2]
    rows = read_results(root / "leaderboard/real/results.jsonl")
    done = {r["cell_id"] for r in rows if r["status"] == "ok"}
    cells = keyed_cells(expand_cells(load_suite("real")))
    keys = {c.cell_id for c in cells}
    delft = [c for c in cells if c.group == "delft"]
    logs = [c for c in cells if load_scenario(c.scenario).world.kind == "log"]
    old = [r for r in rows if r.get("group") == "delft" and r["cell_id"] not in keys]
    assert len(delft) == 60 and len(old) >= 60
    assert {r["base_id"] for r in old} == {c.base_id for c in delft}
    assert logs and all(c.cell_id in done for c in logs)
