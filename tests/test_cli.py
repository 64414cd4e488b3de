"""The ``stereoloc`` command line: list, episode --json, bad input, leaderboard hook."""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import pytest

from stereoloc_gym.cli import main, parse_set

REPO = Path(__file__).resolve().parents[1]

EPISODE = ["episode", "--scenario", "urban_grid", "--optimizer", "pso", "--seed", "3",
           "--frames", "7", "--budget", "15", "--set", 'stereo.mode="noise_model"',
           "--set", "tracker.bootstrap_frames=3", "--set", "outages.intervals_s=[[0.25, 99.0]]",
           "--set", "world.city.blocks_x=2", "--set", "world.city.blocks_y=2",
           "--set", "clutter.moving_cars=0", "--set", "clutter.pedestrians=0",
           "--set", "divergence_m=1000.0"]  # fmt: skip


def test_list_names_everything(capsys):
    assert main(["list"]) == 0
    out = capsys.readouterr().out
    names = ["urban_grid", "missing_gps", "tunnel", "urban_canyon", "dynamic_traffic"]
    names += ["quick", "paper", "stress", "pso", "mpml", "spsl", "pf", "apf", "ga", "sa"]
    for name in names:
        assert f"  {name}\n" in out
    assert main(["list", "--json"]) == 0
    d = json.loads(capsys.readouterr().out)
    from stereoloc_gym import optimizers

    assert d["optimizers"] == optimizers.available()  # plugins included
    assert {"quick", "paper", "stress"} <= set(d["suites"])


def test_episode_json_is_one_object():
    res = subprocess.run(
        [sys.executable, "-m", "stereoloc_gym.cli", *EPISODE, "--json"],
        cwd=REPO, capture_output=True, text=True, timeout=180,
    )  # fmt: skip
    assert res.returncode == 0, res.stderr
    lines = res.stdout.strip().splitlines()
    assert len(lines) == 1
    d = json.loads(lines[0])
    for k in ("mean_translation_m", "rmse_translation_m", "mean_rotation_deg",
              "ms_per_frame", "evaluations_per_frame", "diverged"):  # fmt: skip
        assert k in d
    assert isinstance(d["diverged"], bool)
    assert d["frames"] == 7 and d["optimizer"] == "pso" and d["seed"] == 3


@pytest.mark.parametrize(
    ("argv", "needle"),
    [
        (["bench", "--suite", "no_such_suite"], "unknown suite 'no_such_suite'"),
        (["episode", "--scenario", "nowhere", "--optimizer", "pso"], "unknown scenario"),
        (["episode", "--scenario", "urban_grid", "--optimizer", "zzz"], "unknown optimizer 'zzz'"),
        (
            ["episode", "--scenario", "urban_grid", "--optimizer", "pso", "--set", "stereo.x=1"],
            "stereo.x",
        ),  # fmt: skip
        (
            ["episode", "--scenario", "urban_grid", "--optimizer", "pso", "--set", "oops"],
            "KEY=VALUE",
        ),  # fmt: skip
        (["leaderboard", "/no/such/results.jsonl"], "does not exist"),
    ],
)
def test_bad_input_exits_2(argv, needle, capsys):
    assert main(argv) == 2
    assert needle in capsys.readouterr().err


def test_argparse_errors_exit_2(capsys):
    with pytest.raises(SystemExit) as ei:
        main(["bench", "--suite", "quick", "--workers", "0"])
    assert ei.value.code == 2
    with pytest.raises(SystemExit) as ei:
        main(["bench", "--suite", "quick", "--executor", "dask"])
    assert ei.value.code == 2


def test_bad_suite_file_exits_2(tmp_path, capsys):
    p = tmp_path / "s.toml"
    p.write_text('name = "s"\nseeds = [0]\noptimizers = ["pso"]\nbogus = 1\n'
                 '[[groups]]\nscenario = "urban_grid"\n')  # fmt: skip
    assert main(["bench", "--suite", str(p), "--out", str(tmp_path / "o")]) == 2
    err = capsys.readouterr().err
    assert str(p) in err and "'bogus'" in err


def test_parse_set_values():
    d = parse_set(["a.b=1", "c=false", "d=[[0.5, 2.0]]", 'e="x"', "f=plain"])
    assert d == {"a__b": 1, "c": False, "d": [[0.5, 2.0]], "e": "x", "f": "plain"}


def test_episode_gif(tmp_path, capsys):
    gif = tmp_path / "ep.gif"
    assert main([*EPISODE, "--gif", str(gif)]) == 0
    out = capsys.readouterr().out
    assert "mean_translation_m" in out and str(gif) in out
    from PIL import Image

    with Image.open(gif) as im:
        assert im.n_frames == 7


def test_leaderboard_command(tmp_path, capsys):
    """`stereoloc leaderboard` hands the results file to build_leaderboard."""
    pytest.importorskip("stereoloc_gym.leaderboard")
    import stereoloc_gym.leaderboard.build as lb

    calls = []

    def fake(results_path, out_dir):
        calls.append((Path(results_path), Path(out_dir)))
        return Path(out_dir) / "index.html"

    results = tmp_path / "results.jsonl"
    results.write_text("")
    mp = pytest.MonkeyPatch()
    mp.setattr(lb, "build_leaderboard", fake)
    try:
        assert main(["leaderboard", str(tmp_path), "--out", str(tmp_path / "lb")]) == 0
    finally:
        mp.undo()
    assert calls == [(results, tmp_path / "lb")]
    assert str(tmp_path / "lb" / "index.html") in capsys.readouterr().out


CALIBRATE = ["calibrate", "--scenario", "urban_grid", "--optimizer", "sa", "--budget", "30",
             "--seed", "2", "--frames", "2", "--set", 'stereo.mode="noise_model"',
             "--set", "episode_frames=120", "--set", "outages.intervals_s=[]"]  # fmt: skip


def test_calibrate_json_and_file(tmp_path, capsys):
    from stereoloc_gym.core.rig import read_calibration_file

    out = tmp_path / "calib.json"
    assert main([*CALIBRATE, "--json", "--out", str(out)]) == 0
    d = json.loads(capsys.readouterr().out)
    assert d["optimizer"] == "sa" and d["seed"] == 2 and d["evaluations"] == 30
    assert d["task"]["prune"] is True and len(d["task"]["frames"]) == 2
    assert d["file"] == str(out)
    assert read_calibration_file(out) == tuple(d["vehicle_T_camera_xyzrpy"])
    # the file is what a scenario's rig.calibration_file takes
    from stereoloc_gym.config.loading import load_scenario

    assert load_scenario("urban_grid", rig__calibration_file=str(out)).rig.calibration_file
    assert main([*CALIBRATE, "--no-prune"]) == 0
    text = capsys.readouterr().out
    assert "pruned: False" in text and "translation_mm" in text


def test_calibrate_bad_input_exits_2(capsys):
    assert main([*CALIBRATE[:4], "no_such_opt"]) == 2
    assert "no_such_opt" in capsys.readouterr().err
    assert main([*CALIBRATE, "--set", "rig.calibration_file=/no/such.json"]) == 2
    assert "rig.calibration_file" in capsys.readouterr().err


# --------------------------------------------------------------------------- errors
# Any StereoLocError is one line on stderr and exit code 2; --debug adds the traceback.

#: A cheap episode: 3 frames (GNSS at the first only), noise-model stereo, a small city.
SMALL = ["--seed", "0", "--frames", "3", "--budget", "6", "--set", 'stereo.mode="noise_model"',
         "--set", "tracker.bootstrap_frames=1", "--set", "outages.intervals_s=[[0.05, 99.0]]",
         "--set", "world.city.blocks_x=2", "--set", "world.city.blocks_y=2",
         "--set", "clutter.moving_cars=0", "--set", "clutter.pedestrians=0",
         "--set", "divergence_m=1000.0"]  # fmt: skip


def _cli(*argv: str) -> subprocess.CompletedProcess[str]:
    return subprocess.run([sys.executable, "-m", "stereoloc_gym.cli", *argv], cwd=REPO,
                          capture_output=True, text=True, timeout=120)  # fmt: skip


def _one_error_line(err: str) -> str:
    lines = err.splitlines()
    assert len(lines) == 1, err
    assert lines[0].startswith("stereoloc: error: "), err
    return lines[0]


@pytest.fixture
def bad_scenario(tmp_path: Path) -> Path:
    p = tmp_path / "bad.toml"
    p.write_text('name = "bad"\nrate_hz = "fast"\n')
    return p


def test_malformed_scenario_is_one_line(bad_scenario: Path) -> None:
    res = _cli("episode", "--scenario", str(bad_scenario), "--optimizer", "pso")
    assert res.returncode == 2 and res.stdout == ""
    line = _one_error_line(res.stderr)
    assert f"{bad_scenario}: rate_hz: expected float, got 'fast'" in line


def test_debug_adds_the_traceback(bad_scenario: Path, capsys) -> None:
    res = _cli("--debug", "episode", "--scenario", str(bad_scenario), "--optimizer", "pso")
    assert res.returncode == 2
    err = res.stderr.splitlines()
    assert err[0] == "Traceback (most recent call last):"
    assert any(ln.startswith("stereoloc_gym.config.schema.ScenarioError: ") for ln in err)
    assert err[-1].startswith("stereoloc: error: ") and "rate_hz" in err[-1]
    # --debug after the command works too
    assert main(["episode", "--scenario", str(bad_scenario), "--optimizer", "pso", "--debug"]) == 2
    err = capsys.readouterr().err
    assert "Traceback (most recent call last)" in err and "ScenarioError" in err


def test_unknown_nevergrad_optimizer_is_one_line(capsys) -> None:
    assert main(["episode", "--scenario", "urban_grid", "--optimizer", "ng:NoSuchOpt"]) == 2
    line = _one_error_line(capsys.readouterr().err)
    assert "NoSuchOpt" in line  # "unknown nevergrad optimizer" (or: nevergrad is missing)


def test_broken_cityjson_is_one_line(tmp_path: Path, capsys) -> None:
    city = tmp_path / "broken.city.json"
    city.write_text('{"type": "CityJSON", "version": ')
    scn = tmp_path / "city.toml"
    scn.write_text('name = "broken_city"\nepisode_frames = 3\n'
                   '[world]\nkind = "cityjson"\ncityjson_file = "broken.city.json"\n'
                   '[map]\nkind = "mesh"\n[stereo]\nmode = "noise_model"\n')  # fmt: skip
    assert main(["episode", "--scenario", str(scn), "--optimizer", "pso"]) == 2
    line = _one_error_line(capsys.readouterr().err)
    assert f"{city}: not valid JSON" in line


@pytest.fixture
def raising_plugin(tmp_path: Path, monkeypatch: pytest.MonkeyPatch):
    """An entry-point optimizer plugin whose solve() fails after one evaluation."""
    from stereoloc_gym.optimizers.registry import refresh_plugins

    dist = tmp_path / "raising_plugin-1.0.dist-info"
    dist.mkdir()
    (dist / "METADATA").write_text("Metadata-Version: 2.1\nName: raising-plugin\nVersion: 1.0\n")
    (dist / "entry_points.txt").write_text(
        "[stereoloc_gym.optimizers]\nraising_opt = raising_plugin_mod:Raising\n"
    )
    (tmp_path / "raising_plugin_mod.py").write_text(
        "from stereoloc_gym.optimizers.base import Optimizer\n"
        "class Raising(Optimizer):\n"
        "    def solve(self, task):\n"
        "        task.cost(task.center[None, :])\n"
        "        raise RuntimeError('the plugin has a bug')\n"
    )
    monkeypatch.syspath_prepend(str(tmp_path))
    refresh_plugins()
    yield "raising_opt"
    monkeypatch.undo()
    refresh_plugins()
    sys.modules.pop("raising_plugin_mod", None)


def test_plugin_that_raises_is_one_line_naming_it(raising_plugin: str, capsys) -> None:
    argv = ["episode", "--scenario", "urban_grid", "--optimizer", raising_plugin, *SMALL]
    assert main(argv) == 2
    line = _one_error_line(capsys.readouterr().err)
    assert line == (
        "stereoloc: error: optimizer 'raising_opt' (raising_plugin_mod.Raising), frame 1: "
        "solve() raised RuntimeError: the plugin has a bug"
    )


#: An episode that would take many minutes on a CPU (real SGBM, the full city).
LONG_EPISODE = ["episode", "--scenario", "urban_grid", "--optimizer", "pso", "--frames", "2000"]


def _unwritable_cases(blocked: Path) -> list[tuple[str, list[str]]]:
    suite = blocked.parent / "suite.toml"
    results = blocked.parent / "results.jsonl"
    target = blocked / "sub" / "out"
    return [
        ("--gif", [*LONG_EPISODE, "--gif", f"{target}.gif"]),
        ("--out", [*CALIBRATE, "--frames", "15", "--budget", "500", "--out", f"{target}.json"]),
        ("--out", ["export", "--scenario", "urban_grid", "--frames", "2000", "--out", str(target)]),
        ("--out", ["bench", "--suite", str(suite), "--out", str(target)]),
        ("--leaderboard", ["bench", "--suite", str(suite), "--out", str(blocked.parent / "runs"),
                           "--leaderboard", str(target)]),  # fmt: skip
        ("--out", ["leaderboard", str(results), "--out", str(target)]),
    ]


@pytest.mark.parametrize("case", range(6))
def test_unwritable_output_fails_before_the_work(case: int, tmp_path: Path, capsys) -> None:
    """An output path under a regular file is refused at once: nothing runs, nothing is
    written (the episode, calibration, export and bench asked for would take minutes)."""
    import time

    blocked = tmp_path / "plain.txt"
    blocked.write_text("not a directory")
    (tmp_path / "suite.toml").write_text('name = "s"\nseeds = [0]\noptimizers = ["pso"]\n'
                                         '[[groups]]\nscenario = "urban_grid"\n')  # fmt: skip
    (tmp_path / "results.jsonl").write_text("")
    before = sorted(p.relative_to(tmp_path) for p in tmp_path.rglob("*"))
    option, argv = _unwritable_cases(blocked)[case]
    t0 = time.perf_counter()
    assert main(argv) == 2
    elapsed = time.perf_counter() - t0
    line = _one_error_line(capsys.readouterr().err)
    target = argv[argv.index(option) + 1]
    assert line == (
        f"stereoloc: error: {option} {target!r}: {str(blocked)!r} is a file, not a directory"
    )
    assert elapsed < 30.0, f"took {elapsed:.1f} s: the work started before the check"
    assert sorted(p.relative_to(tmp_path) for p in tmp_path.rglob("*")) == before
    assert blocked.read_text() == "not a directory"
