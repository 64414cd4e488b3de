"""The bench runner's replay cache: one render per (scenario, seed), results as live."""

from __future__ import annotations

import json

from stereoloc_gym.bench.replay_cache import cached_episode_dir, replay_env, scenario_hash
from stereoloc_gym.bench.runner import run_suite
from stereoloc_gym.config.loading import load_scenario
from stereoloc_gym.sources.recorded import RecordedSource

OVERRIDES = {
    "episode_frames": 6,
    "stereo__mode": "noise_model",
    "outages__intervals_s": [[0.25, 99.0]],
    "tracker__bootstrap_frames": 3,
    "tracker__budget": 20,
    "cost__backend": "fast",
    "world__city__blocks_x": 2,
    "world__city__blocks_y": 2,
}

SUITE = """name = "tiny"
seeds = [0]
optimizers = ["mpml", "pso"]
[overrides]
episode_frames = 6
stereo.mode = "noise_model"
outages.intervals_s = [[0.25, 99.0]]
tracker.bootstrap_frames = 3
tracker.budget = 20
cost.backend = "fast"
world.city.blocks_x = 2
world.city.blocks_y = 2
[[groups]]
name = "g"
scenario = "urban_grid"
"""

VOLATILE = {"ms_per_frame", "ms_per_frame_tracked"}


def _rows(path):
    rows = [json.loads(line) for line in path.read_text().splitlines()]
    return {r["cell_id"]: r for r in rows}


def test_replayed_suite_equals_live_suite(tmp_path):
    suite = tmp_path / "tiny.toml"
    suite.write_text(SUITE)
    replayed = _rows(run_suite(suite, tmp_path / "a", progress=False))
    live = _rows(run_suite(suite, tmp_path / "b", progress=False, replay=False))
    assert replayed.keys() == live.keys() and len(live) == 2
    for cid, row in live.items():
        assert row["status"] == replayed[cid]["status"] == "ok"
        a = {k: v for k, v in row["summary"].items() if k not in VOLATILE}
        b = {k: v for k, v in replayed[cid]["summary"].items() if k not in VOLATILE}
        assert a == b
        est = f"trajectories/{cid}.est.tum"
        assert (tmp_path / "a" / est).read_text() == (tmp_path / "b" / est).read_text()
    cache = sorted(p.name for p in (tmp_path / "a" / ".replay").iterdir())
    scn = load_scenario("urban_grid", **OVERRIDES)
    key = scenario_hash(scn, sensors_only=True)
    assert cache == [f"urban_grid-{key}-s0"]  # one render for both optimizers
    assert not (tmp_path / "b" / ".replay").exists()


def test_cache_entry_per_scenario_content_and_seed(tmp_path):
    env = replay_env("urban_grid", OVERRIDES, 3, tmp_path)
    try:
        assert isinstance(env.unwrapped.source, RecordedSource)
    finally:
        env.close()
    scn = load_scenario("urban_grid", **OVERRIDES)
    path = cached_episode_dir(tmp_path, scn, 3)
    stamp = (path / "manifest.json").stat().st_mtime_ns
    replay_env("urban_grid", OVERRIDES, 3, tmp_path).close()  # reused, not rendered again
    assert (path / "manifest.json").stat().st_mtime_ns == stamp
    edited = load_scenario("urban_grid", **{**OVERRIDES, "route__seed": 9})
    assert scenario_hash(edited) != scenario_hash(scn)
    assert cached_episode_dir(tmp_path, scn, 4) != path
    # the tracker section shapes no sensor data: a budget sweep shares the rendering
    budget = load_scenario("urban_grid", **{**OVERRIDES, "tracker__budget": 77})
    assert scenario_hash(budget) != scenario_hash(scn)
    assert cached_episode_dir(tmp_path, budget, 3) == path
    # the file path is not part of the content
    assert scenario_hash(load_scenario(scn.source_file, **OVERRIDES)) == scenario_hash(scn)


def test_a_prior_map_of_another_kind_replays_the_same_rendering(tmp_path):
    """The prior map is not recorded (it is built from the world at reset, the survey's
    noise from world.seed): a point-map cell replays the mesh-map cell's rendering and
    equals its own live run."""
    mesh = load_scenario("urban_grid", **OVERRIDES)
    points = load_scenario("urban_grid", **{**OVERRIDES, "map__kind": "points"})
    assert scenario_hash(points) != scenario_hash(mesh)
    assert cached_episode_dir(tmp_path, points, 0) == cached_episode_dir(tmp_path, mesh, 0)
    # nor is the splat size that draws it; a mesh scenario keeps its key
    small = load_scenario("urban_grid", **{**OVERRIDES, "map__kind": "points",
                                           "cost__point_size_px": 1.0})  # fmt: skip
    assert scenario_hash(small) != scenario_hash(points)
    assert cached_episode_dir(tmp_path, small, 0) == cached_episode_dir(tmp_path, mesh, 0)
    suite = tmp_path / "tiny.toml"
    suite.write_text(SUITE)
    run_suite(suite, tmp_path / "a", progress=False)  # renders with the mesh map
    entry = cached_episode_dir(tmp_path / "a" / ".replay", mesh, 0)
    stamp = (entry / "manifest.json").stat().st_mtime_ns
    pts = tmp_path / "tiny_points.toml"
    pts.write_text(SUITE.replace('name = "tiny"', 'name = "tiny_points"')
                   .replace("[[groups]]", 'map.kind = "points"\n[[groups]]'))  # fmt: skip
    replayed = _rows(run_suite(pts, tmp_path / "a", progress=False))
    live = _rows(run_suite(pts, tmp_path / "b", progress=False, replay=False))
    assert (entry / "manifest.json").stat().st_mtime_ns == stamp  # not rendered again
    assert [p.name for p in (tmp_path / "a" / ".replay").iterdir()] == [entry.name]
    assert len(live) == 2
    for cid, row in live.items():
        assert row["map"]["kind"] == "points" and row["status"] == "ok"
        a = {k: v for k, v in row["summary"].items() if k not in VOLATILE}
        b = {k: v for k, v in replayed[cid]["summary"].items() if k not in VOLATILE}
        assert a == b
        est = f"trajectories/{cid}.est.tum"
        assert (tmp_path / "a" / est).read_text() == (tmp_path / "b" / est).read_text()


def test_key_follows_the_world_file_and_a_city_model_replays(tmp_path):
    """The key covers the bytes of the file the world is read from; a CityJSON world
    (delft) goes through the cache like a procedural one."""
    import shutil

    from stereoloc_gym.config.paths import resolve_world_path

    delft = load_scenario("delft")
    local = tmp_path / "delft.toml"
    shutil.copy(delft.source_file, local)
    (tmp_path / "data" / "cityjson").mkdir(parents=True)
    model = tmp_path / "data" / "cityjson" / "delft.city.json"
    shutil.copy(resolve_world_path(delft), model)
    before = scenario_hash(load_scenario(local))
    assert before == scenario_hash(delft)  # same content, other path
    model.write_text(model.read_text() + "\n")
    assert scenario_hash(load_scenario(local)) != before

    over = {"episode_frames": 3, "stereo__mode": "noise_model", "tracker__budget": 10}
    env = replay_env("delft", over, 0, tmp_path / "cache")
    try:
        assert isinstance(env.unwrapped.source, RecordedSource)
        obs, _ = env.reset(seed=0)
        assert obs["mask"].any()
    finally:
        env.close()


def _tiny_cells(tmp_path, seeds="[0, 1]"):
    from stereoloc_gym.bench.content import keyed_cells
    from stereoloc_gym.bench.suites import expand_cells, load_suite

    suite = tmp_path / "tiny.toml"
    suite.write_text(SUITE.replace("seeds = [0]", f"seeds = {seeds}"))
    return suite, keyed_cells(expand_cells(load_suite(suite)))


def test_renderings_start_first_and_no_episode_is_rendered_twice(tmp_path):
    from stereoloc_gym.bench.executors import next_cell, replay_order, replay_paths

    _, cells = _tiny_cells(tmp_path)
    replays = replay_paths(cells, str(tmp_path / ".replay"))
    by_seed = {c.seed: replays[c.cell_id] for c in cells}
    assert len(cells) == 4 and len(set(by_seed.values())) == 2
    assert all(replays[c.cell_id] == by_seed[c.seed] for c in cells)
    assert replay_paths(cells, None) == {c.cell_id: None for c in cells}

    order = replay_order(cells, replays)
    assert sorted(c.cell_id for c in order) == sorted(c.cell_id for c in cells)
    assert {order[0].seed, order[1].seed} == {0, 1}  # one rendering per episode first
    assert [c.cell_id for c in order[2:]] == [c.cell_id for c in cells if c not in order[:2]]

    todo = [c for c in order if c.seed == 0]
    s0 = by_seed[0]
    assert next_cell(todo, replays, {s0}) is None  # wait: another worker renders it
    assert len(todo) == 2
    mixed = list(order[2:])  # one cell of each seed left
    got = next_cell(mixed, replays, {s0})
    assert got is not None and got.seed == 1 and [c.seed for c in mixed] == [0]
    s0.mkdir(parents=True)
    (s0 / "manifest.json").write_text("{}")  # rendered: the cells of s0 may go
    assert next_cell(todo, replays, {s0}) is not None and len(todo) == 1
    assert replay_order(cells, replays)[0].seed == 1  # only s1 is still to render


def test_cells_that_play_live_wait_for_no_rendering(tmp_path):
    """Calibration cells and trackers that need live services do not use the replay:
    they neither take a rendering's place in front nor hold back cells of its episode."""
    from stereoloc_gym.bench.content import keyed_cells
    from stereoloc_gym.bench.executors import replay_paths
    from stereoloc_gym.bench.suites import expand_cells, load_suite
    from stereoloc_gym.bench.worker import uses_replay

    cells = keyed_cells(expand_cells(load_suite("paper")))
    cal = [c for c in cells if c.task == "calibration"]
    quick = keyed_cells(expand_cells(load_suite("quick")))
    live = [c for c in quick if not uses_replay(c.task, c.optimizer)]
    replayed = [c for c in quick if uses_replay(c.task, c.optimizer)]
    assert cal and live and replayed
    assert {c.optimizer for c in live} >= {"citymodel_laser"}
    paths = replay_paths(cal + quick, str(tmp_path / ".replay"))
    assert all(paths[c.cell_id] is None for c in cal + live)
    synthetic = [c for c in replayed if c.scenario not in ("kitti06_clip", "kitti01_turn")]
    assert synthetic and all(paths[c.cell_id] is not None for c in synthetic)


def test_two_workers_on_one_episode_equal_one_worker(tmp_path):
    suite, _ = _tiny_cells(tmp_path, seeds="[0]")
    one = _rows(run_suite(suite, tmp_path / "one", progress=False, workers=1))
    two = _rows(run_suite(suite, tmp_path / "two", progress=False, workers=2))
    assert one.keys() == two.keys() and len(one) == 2
    for cid, row in one.items():
        assert row["status"] == two[cid]["status"] == "ok"
        a = {k: v for k, v in row["summary"].items() if k not in VOLATILE}
        b = {k: v for k, v in two[cid]["summary"].items() if k not in VOLATILE}
        assert a == b
    assert [p.name for p in (tmp_path / "two" / ".replay").iterdir()] == [
        p.name for p in (tmp_path / "one" / ".replay").iterdir()
    ]
