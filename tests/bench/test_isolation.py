"""Bench isolation: a cell that kills its worker process or never returns fails alone.

The misbehaving optimizers are real entry-point plugins (a hand-written dist-info and
module in ``tmp_path``), reached by the spawned worker processes through ``sys.path``
(multiprocessing passes it on) and ``PYTHONPATH`` (for the CLI subprocess).
"""

from __future__ import annotations

import os
import signal
import subprocess
import sys
import textwrap
from pathlib import Path

import pytest

from stereoloc_gym.bench import runner as bench
from stereoloc_gym.bench.executors import DEFAULT_CELL_TIMEOUT_S, BenchError
from stereoloc_gym.bench.results import read_results, read_steps
from stereoloc_gym.bench.runner import run_suite
from stereoloc_gym.cli import build_parser
from stereoloc_gym.optimizers.registry import refresh_plugins

REPO = Path(__file__).resolve().parents[2]

PLUGIN_MODULE = '''\
"""Optimizers that misbehave: one kills its own process, one never returns; and one that
is in flight, by construction, when the first killer dies."""

import os
import signal
import time
from pathlib import Path

from stereoloc_gym.optimizers.base import FrameResult, Optimizer

MARK = Path(os.environ["BAD_OPTS_MARK"])


class Killer(Optimizer):
    def solve(self, task):
        MARK.touch()
        os.kill(os.getpid(), signal.SIGKILL)


class Patient(Optimizer):
    """Returns the box centre; its first frame waits until a killer is about to die."""

    waited = False

    def solve(self, task):
        if not self.waited:
            t0 = time.monotonic()
            while not MARK.exists():
                if time.monotonic() - t0 > 120:
                    raise TimeoutError("no killer ran beside this cell")
                time.sleep(0.05)
            time.sleep(2.0)  # the killer's process is dead by now
            self.waited = True
        f = task.cost(task.center[None, :])
        return FrameResult(x=task.center, cost=float(f[0]), evaluations=1)


class Sleeper(Optimizer):
    def solve(self, task):
        while True:
            time.sleep(3600)
'''


@pytest.fixture
def bad_plugins(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> Path:
    """``killer`` and ``sleeper`` registered through the entry-point group, on ``sys.path``
    and ``PYTHONPATH``; undone afterwards."""
    site = tmp_path / "site"
    dist = site / "bad_opts-0.1.dist-info"
    dist.mkdir(parents=True)
    (dist / "METADATA").write_text("Metadata-Version: 2.1\nName: bad-opts\nVersion: 0.1\n")
    entry_points = ["[stereoloc_gym.optimizers]", "killer = bad_opts_mod:Killer",
                    "sleeper = bad_opts_mod:Sleeper", "patient = bad_opts_mod:Patient",
                    ""]  # fmt: skip
    (dist / "entry_points.txt").write_text("\n".join(entry_points))
    (site / "bad_opts_mod.py").write_text(PLUGIN_MODULE)
    monkeypatch.syspath_prepend(str(site))
    old = os.environ.get("PYTHONPATH")
    monkeypatch.setenv("PYTHONPATH", str(site) + (os.pathsep + old if old else ""))
    monkeypatch.setenv("BAD_OPTS_MARK", str(tmp_path / "a-killer-ran"))
    refresh_plugins()
    yield site
    monkeypatch.undo()
    refresh_plugins()
    sys.modules.pop("bad_opts_mod", None)


def tiny_suite(tmp_path: Path, optimizers: list[str], seeds: list[int], first: str = "") -> Path:
    """A suite of 8-frame noise-model ``urban_grid`` cells (2 bootstrap frames); ``first``:
    the optimizer of a one-cell group (seed 0) before them."""
    text = textwrap.dedent(
        f"""\
        name = "iso"
        seeds = {seeds}
        optimizers = {optimizers!r}

        [overrides]
        episode_frames = 8
        divergence_m = 1000.0
        stereo__mode = "noise_model"
        cost__backend = "fast"
        tracker.bootstrap_frames = 2
        tracker.budget = 20
        world.city.blocks_x = 2
        world.city.blocks_y = 2
        clutter.moving_cars = 0
        clutter.pedestrians = 0

        [[groups]]
        name = "g"
        scenario = "urban_grid"
        """
    ).replace("'", '"')
    if first:
        head = f'[[groups]]\nname = "first"\nscenario = "urban_grid"\noptimizers = ["{first}"]\n'
        text = text.replace("[[groups]]", head + "seeds = [0]\n\n[[groups]]", 1)
    p = tmp_path / "iso.toml"
    p.write_text(text)
    return p


def _by_optimizer(out: Path) -> dict[str, list[dict]]:
    rows: dict[str, list[dict]] = {}
    for r in read_results(out / "results.jsonl"):
        rows.setdefault(r["optimizer"], []).append(r)
    return rows


DIED = "worker process died (signal 9 SIGKILL) twice running it"


@pytest.mark.slow  # real worker processes rendering real episodes: about 1.5 min
@pytest.mark.parametrize(("workers", "seeds"), [(2, [0, 1]), (1, [0])])
def test_a_cell_that_kills_its_worker_fails_alone(tmp_path, bad_plugins, workers, seeds):
    """With 2 workers the ``patient`` cell runs beside the first killer and outlives it."""
    first = "patient" if workers > 1 else ""
    suite = tiny_suite(tmp_path, ["killer", "sa"], seeds, first=first)
    out = tmp_path / "out"
    run_suite(suite, out, workers=workers, progress=False)  # this process survives
    rows = _by_optimizer(out)
    if first:
        (patient,) = rows.pop("patient")
        assert patient["status"] == "ok" and patient["summary"]["frames"] == 8, patient["error"]
        assert patient["wall_time_s"] > 2.0  # it did wait for the killer
    n_ok = len(seeds) + bool(first)
    assert sorted(r["seed"] for r in rows["killer"]) == seeds
    assert sorted(r["seed"] for r in rows["sa"]) == seeds
    for r in rows["killer"]:
        assert r["status"] == "failed" and r["error"] == DIED and r["summary"] is None
    for r in rows["sa"]:
        assert r["status"] == "ok" and r["error"] is None, r["error"]
        assert r["summary"]["frames"] == 8
    st = bench.last_run
    assert st.computed == n_ok + len(seeds) and st.failed == len(seeds)
    assert sorted(st.failed_ids) == sorted(r["cell_id"] for r in rows["killer"])
    assert len(read_steps(out)) == n_ok
    # --retry-failed reruns only the killer's cells, which fail the same way again
    before = {r["cell_id"]: r for r in rows["sa"]}
    run_suite(suite, out, workers=workers, progress=False, retry_failed=True)
    again = _by_optimizer(out)
    assert bench.last_run.computed == len(seeds) and bench.last_run.failed == len(seeds)
    assert [r["error"] for r in again["killer"]] == [DIED] * len(seeds)
    assert {r["cell_id"]: r for r in again["sa"]} == before  # untouched, not doubled


@pytest.mark.slow  # waits out a 40 s limit: about 1 min
def test_a_cell_that_never_returns_times_out(tmp_path, bad_plugins):
    """Through the CLI: ``--cell-timeout 40`` kills the sleeper's cell and the suite goes
    on in a fresh process (one worker: the limit is far above the ok cells' run time
    even on a loaded machine)."""
    suite = tiny_suite(tmp_path, ["sa", "sleeper", "mpml"], [0])
    out = tmp_path / "out"
    cmd = [sys.executable, "-m", "stereoloc_gym.cli", "bench", "--suite", str(suite), "--out",
           str(out), "--workers", "1", "--no-progress", "--cell-timeout", "40"]  # fmt: skip
    proc = subprocess.Popen(cmd, cwd=REPO, stdout=subprocess.PIPE, stderr=subprocess.PIPE,
                            text=True, start_new_session=True)  # fmt: skip
    try:
        stdout, stderr = proc.communicate(timeout=400)  # bounds a hang, not a speed check
    except subprocess.TimeoutExpired:
        os.killpg(proc.pid, signal.SIGKILL)
        proc.communicate()
        pytest.fail("the bench did not finish: the sleeping cell was not stopped")
    assert proc.returncode == 1, stderr  # 1: the run finished with failed cells
    assert "3 cells computed (1 failed)" in stdout
    rows = _by_optimizer(out)
    (slept,) = rows["sleeper"]
    assert slept["status"] == "failed" and slept["error"] == "timed out after 40 s"
    assert slept["wall_time_s"] >= 40 and slept["summary"] is None
    assert f"failed: {slept['cell_id']}: timed out after 40 s" in stderr
    for name in ("sa", "mpml"):
        (ok,) = rows[name]
        assert ok["status"] == "ok" and ok["summary"]["frames"] == 8, ok["error"]
    assert set(read_steps(out)) == {rows["sa"][0]["cell_id"], rows["mpml"][0]["cell_id"]}


def test_cell_timeout_arguments(tmp_path):
    parse = build_parser().parse_args
    base = ["bench", "--suite", "quick"]
    assert parse(base).cell_timeout == DEFAULT_CELL_TIMEOUT_S
    assert parse([*base, "--cell-timeout", "90.5"]).cell_timeout == 90.5
    for off in ("0", "none", "None"):
        assert parse([*base, "--cell-timeout", off]).cell_timeout is None
    for bad in ("-1", "nan", "inf", "soon"):
        with pytest.raises(SystemExit):
            parse([*base, "--cell-timeout", bad])
    suite = tiny_suite(tmp_path, ["sa"], [0])
    for bad in (-1.0, float("nan"), "soon"):
        with pytest.raises(BenchError, match="cell_timeout_s"):
            run_suite(suite, tmp_path / "o", cell_timeout_s=bad, progress=False)
    assert not (tmp_path / "o" / "results.jsonl").exists()
