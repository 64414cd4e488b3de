"""Leaderboard: determinism, golden files, failed cells, ranking, significance, plots.

The recorded run under ``tests/data/leaderboard/`` is written by its
``make_fixture.py``. When a change is meant to move the numbers or the layout, rebuild
the golden files with::

    STEREOLOC_REGEN_GOLDEN=1 pytest tests/leaderboard/test_leaderboard.py -k golden

(or ``python tests/data/leaderboard/make_fixture.py --golden``) and review the diff of
``tests/data/leaderboard/expected/``.
"""

from __future__ import annotations

import math
import os
import re
import shutil
import subprocess
import tempfile
from pathlib import Path

import numpy as np
import pytest
from PIL import Image
from scipy.stats import mannwhitneyu

from stereoloc_gym.bench.results import dumps_line
from stereoloc_gym.leaderboard.build import build_leaderboard
from stereoloc_gym.leaderboard.group_tables import MARK, fmt_p
from stereoloc_gym.leaderboard.stats import (
    bootstrap_interval,
    compare_to_best,
    holm,
    min_paired_p,
    min_two_sided_p,
    optimizer_stats,
    paired_permutation_p,
)

DATA = Path(__file__).parents[1] / "data" / "leaderboard"
RESULTS = DATA / "results.jsonl"
EXPECTED = DATA / "expected"
CHROMIUM = "/usr/bin/chromium"


@pytest.fixture(scope="module")
def built(tmp_path_factory) -> Path:
    out = tmp_path_factory.mktemp("lb_a")
    index = build_leaderboard(RESULTS, out)
    assert index == out / "index.html"
    return out


def test_same_inputs_give_identical_pages(built, tmp_path):
    other = tmp_path / "nested" / "lb_b"
    build_leaderboard(RESULTS, other)
    for name in ("README.md", "index.html"):
        assert (built / name).read_bytes() == (other / name).read_bytes(), name
    assert sorted(p.name for p in built.glob("*.png")) == sorted(
        p.name for p in other.glob("*.png")
    )


def test_golden(built):
    if os.environ.get("STEREOLOC_REGEN_GOLDEN"):
        EXPECTED.mkdir(exist_ok=True)
        for name in ("README.md", "index.html"):
            shutil.copyfile(built / name, EXPECTED / name)
        pytest.skip("golden files regenerated; review the diff of tests/data/leaderboard/expected")
    for name in ("README.md", "index.html"):
        got = (built / name).read_text(encoding="utf-8")
        want = (EXPECTED / name).read_text(encoding="utf-8")
        assert got == want, (
            f"{name} differs from tests/data/leaderboard/expected/{name}; if the change is "
            "intended: STEREOLOC_REGEN_GOLDEN=1 pytest tests/leaderboard/test_leaderboard.py "
            "-k golden"
        )


def test_failed_cell_is_shown_not_dropped(built):
    readme = (built / "README.md").read_text(encoding="utf-8")
    page = (built / "index.html").read_text(encoding="utf-8")
    # the failed row in the urban_grid table, with its error's first line only
    row = next(ln for ln in readme.splitlines() if ln.startswith("| — | ga |"))
    assert "failed: RuntimeError: EGL context lost \\| while rendering frame 7" in row
    assert "Traceback" not in readme and "Traceback" not in page
    assert "quick-urban_grid-ga-s0" in readme
    assert '<tr class="failed">' in page and "quick-urban_grid-ga-s0" in page
    assert "EGL context lost | while rendering frame 7" in page
    assert "1 failed" in readme and "1 failed" in page


def test_fixture_tables(built):
    readme = (built / "README.md").read_text(encoding="utf-8")
    # the fixture's levels are mpml < pso < pf in every plain group
    for section in ("## missing_gps · core", "## urban_grid · core"):
        body = readme.split(section, 1)[1].split("\n## ", 1)[0]
        ranked = re.findall(r"^\| (\d) \| (\w+) \|", body, flags=re.M)
        assert ranked == [("1", "mpml"), ("2", "pso"), ("3", "pf")], section
        # 3 paired seeds: the exact test cannot reach 0.05, said once, no marker
        assert body.count("smallest p this test can give is 2 / 2^3") == 1
        assert MARK + " |" not in body
    assert "| 2/3 |" in readme  # success: the diverging pf run on missing_gps
    assert "### Table 3 — MPML vs PF vs APF" in readme
    assert "PSO 0.62 ± 0.08, GA 1.52 ± 0.6 and SA 1.32 ± 0.5" in readme
    assert "stereoloc bench --suite quick --workers 2" in readme
    assert "stereoloc leaderboard runs/quick/results.jsonl --out leaderboard" in readme
    assert "- seeds: 0, 1, 2" in readme and "- suites: quick" in readme
    assert "numpy 2.1.3" in readme


def test_page_images_exist_and_are_pngs(built):
    page = (built / "index.html").read_text(encoding="utf-8")
    # one inline script (the table sorting), nothing loaded from elsewhere
    assert page.count("<script") == 1 and "<script>" in page and "<script src" not in page
    assert "http://" not in page and "https://" not in page
    srcs = re.findall(r'<img src="([^"]+)"', page)
    assert len(srcs) == 3 * 4 and len(set(srcs)) == len(srcs)
    for src in srcs:
        assert re.fullmatch(r"[A-Za-z0-9._-]+\.png", src), src
        p = built / src
        assert p.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n", src
        with Image.open(p) as im:
            im.verify()
        with Image.open(p) as im:
            a = np.asarray(im.convert("L"), dtype=np.float64)
        assert a.shape[0] > 100 and a.shape[1] > 100 and a.std() > 5, src


def _row(scenario: str, opt: str, seed: int, mean_m: float, status: str = "ok") -> dict:
    summary = None
    if status == "ok":
        summary = {
            "frames": 10, "mean_translation_m": mean_m, "rmse_translation_m": mean_m * 1.1,
            "median_translation_m": mean_m, "max_translation_m": mean_m * 2,
            "share_under_0_5m": 0.5, "mean_rotation_deg": mean_m, "rmse_rotation_deg": mean_m,
            "mean_feature_space": mean_m, "diverged": False, "divergence_frame": -1,
            "mean_translation_m_outage": None, "ms_per_frame": 10.0 + seed,
            "evaluations_per_frame": 100.0,
        }  # fmt: skip
    return {
        "cell_id": f"{scenario}-{opt}-s{seed}", "suite": "t", "group": "g", "table": "",
        "tables": [], "dataset": "synthetic", "scenario": scenario, "optimizer": opt,
        "seed": seed, "overrides": {}, "optimizer_params": {}, "status": status,
        "error": None if status == "ok" else "ValueError: bad\nTraceback", "summary": summary,
        "wall_time_s": 1.0, "finished_at": "x", "executor": "inline", "versions": {},
    }  # fmt: skip


def _write(tmp: Path, rows: list[dict]) -> Path:
    p = tmp / "results.jsonl"
    p.write_text("".join(dumps_line(r) for r in rows), encoding="utf-8")
    return p


def _body(readme: str, scenario: str) -> list[str]:
    body = readme.split(f"## {scenario} · g", 1)[1].split("\n## ", 1)[0]
    return [ln for ln in body.splitlines() if ln.startswith("| ") and not ln.startswith("| rank")]


def test_ranking_on_known_data(tmp_path):
    levels = {"zeta": 0.3, "alpha": 0.9, "mid": 0.5, "tie_b": 0.7, "tie_a": 0.7}
    rows = [_row("s", o, k, m + 0.01 * k) for o, m in levels.items() for k in range(3)]
    rows.append(_row("s", "broken", 0, 0.0, status="failed"))
    # plots on: no steps.jsonl, no trajectories -> "no data" figures, still valid PNGs
    build_leaderboard(_write(tmp_path, rows), tmp_path / "out")
    lines = _body((tmp_path / "out" / "README.md").read_text(encoding="utf-8"), "s")
    names = [ln.split(" | ")[1] for ln in lines]
    assert names == ["zeta", "mid", "tie_a", "tie_b", "alpha", "broken"]
    assert lines[0].startswith("| 1 | zeta | 3 | 0.310 ± 0.010 |")
    assert "failed: ValueError: bad" in lines[-1]
    for src in re.findall(r'<img src="([^"]+)"', (tmp_path / "out" / "index.html").read_text()):
        assert (tmp_path / "out" / src).read_bytes()[:4] == b"\x89PNG"


def test_holm_and_min_p():
    assert holm([0.01, 0.04, 0.03]) == pytest.approx([0.03, 0.06, 0.06])
    assert holm([0.5]) == [0.5]
    assert min_two_sided_p(3, 3) == pytest.approx(0.1)
    assert min_two_sided_p(8, 8) == pytest.approx(2 / 12870)
    # the bound is what scipy's exact test gives for fully separated samples
    p = mannwhitneyu([1, 2, 3], [4, 5, 6], alternative="two-sided", method="exact").pvalue
    assert p == pytest.approx(min_two_sided_p(3, 3))
    # the paired sign-flip test's floor: 2 / 2^n, reached when every pair agrees in sign
    assert min_paired_p(3) == pytest.approx(0.25) and min_paired_p(10) == pytest.approx(2 / 1024)
    assert paired_permutation_p([1, 2, 3], [4, 5, 7]) == pytest.approx(min_paired_p(3))


@pytest.mark.parametrize("n_seeds", [3, 8])
def test_significance_marker_needs_enough_seeds(tmp_path, n_seeds):
    rng = np.random.default_rng(7)
    rows = []
    for k in range(n_seeds):
        rows.append(_row("s", "good", k, 0.3 + 0.02 * rng.random()))
        rows.append(_row("s", "bad", k, 1.0 + 0.02 * rng.random()))
        rows.append(_row("s", "same", k, 0.3 + 0.02 * rng.random()))
    ranked = optimizer_stats(rows)
    comps = compare_to_best(ranked)
    best = ranked[0].optimizer
    assert best in ("good", "same") and set(comps) == {"good", "same", "bad"} - {best}
    bad = comps["bad"]
    other = comps[({"good", "same"} - {best}).pop()]
    # paired by seed: the raw p of the clear difference is the sign-flip test's floor
    assert bad.pairs == n_seeds and bad.p == pytest.approx(min_paired_p(n_seeds))
    assert bad.p_holm == pytest.approx(min(1.0, 2 * bad.p))  # the smaller of 2 p's
    assert other.p > 0.05 and not other.significant
    readme = build_leaderboard(_write(tmp_path, rows), tmp_path / "out", plots=False)
    readme = (tmp_path / "out" / "README.md").read_text(encoding="utf-8")
    bad_line = next(ln for ln in _body(readme, "s") if " | bad | " in ln)
    if n_seeds == 3:
        assert bad.p_holm == pytest.approx(0.5) and bad.n_too_small and not bad.significant
        assert bad_line.endswith("| 0.500 |") and MARK not in bad_line
        assert "smallest p this test can give is 2 / 2^3" in readme
        assert readme.count("smallest p this test can give") == 1  # once per table
    else:
        assert bad.p_holm < 0.05 and bad.significant and not bad.n_too_small
        assert bad_line.endswith(f"| {fmt_p(bad.p_holm)} {MARK} |")
        assert f"{MARK} marks a significant difference at α = 0.05" in readme
        assert "smallest p this test can give" not in readme
    assert math.isfinite(bad.p)


def test_paired_test_matches_a_brute_force_enumeration():
    rng = np.random.default_rng(3)
    for n in (1, 4, 7, 11):
        a, b = rng.normal(size=n), rng.normal(size=n) + 0.3
        d = a - b
        flips = [
            abs(sum(((-1) ** ((m >> i) & 1)) * d[i] for i in range(n))) / n
            for m in range(1 << n)
        ]
        want = np.mean(np.array(flips) >= abs(d.mean()) - 1e-12)
        assert paired_permutation_p(a, b) == pytest.approx(want, abs=1e-12)
    assert paired_permutation_p([0.5, 0.5], [0.5, 0.5]) == 1.0
    # beyond the exact limit: Monte Carlo from a fixed seed, deterministic
    a, b = rng.normal(size=25), rng.normal(size=25) + 1.0
    p1, p2 = paired_permutation_p(a, b), paired_permutation_p(a, b)
    assert p1 == p2 and p1 < 0.01


def test_bootstrap_interval_brackets_the_mean_and_is_reproducible():
    v = [0.2, 0.4, 0.5, 0.9, 0.3, 0.6]
    lo, hi = bootstrap_interval(v)
    assert lo < np.mean(v) < hi and (lo, hi) == bootstrap_interval(v)
    assert min(v) <= lo and hi <= max(v)
    assert all(math.isnan(x) for x in bootstrap_interval([0.4]))


def _shoot(url: str, png: Path, width: int = 1280, height: int = 2000) -> np.ndarray:
    with tempfile.TemporaryDirectory() as profile:
        cmd = [
            CHROMIUM, "--headless", "--no-sandbox", "--disable-gpu", "--disable-quic",
            "--no-first-run", "--disable-background-networking", "--disable-component-update",
            "--disable-sync", f"--user-data-dir={profile}", f"--screenshot={png}",
            f"--window-size={width},{height}", "--hide-scrollbars", url,
        ]  # fmt: skip
        subprocess.run(cmd, check=True, capture_output=True, timeout=120)
    with Image.open(png) as im:
        return np.asarray(im.convert("RGB"), dtype=np.float64)


@pytest.mark.slow
@pytest.mark.parametrize("width", [800, 1600])
def test_page_renders_in_headless_chromium(built, tmp_path, width):
    """The page at a narrow and a wide window; its layout facts are checked in
    tests/leaderboard/test_page.py (test_layout_at_800_and_1600_px)."""
    if not Path(CHROMIUM).exists():
        pytest.skip(f"{CHROMIUM} not installed (apt-get install -y chromium)")
    # tall enough to hold the tables, their notes and the first row of plots at both widths
    shot = _shoot((built / "index.html").as_uri(), tmp_path / "page.png", width, 3200)
    assert shot.shape[:2] == (3200, width)
    assert shot.std() > 20, "the screenshot is blank"
    # the same page with its PNGs missing: the figures must be what differs
    bare = tmp_path / "bare"
    shutil.copytree(built, bare, ignore=shutil.ignore_patterns("*.png"))
    noimg = _shoot((bare / "index.html").as_uri(), tmp_path / "noimg.png", width, 3200)
    diff = np.abs(shot - noimg).max(axis=2) > 30
    assert diff[:400].mean() < 0.01, "the header part should not change"
    assert diff.mean() > 0.05, "the plots did not load (page looks the same without them)"
    # nothing is drawn beyond the right edge of the content: the right margin is blank
    margin = shot[:, -8:]
    assert (margin > 250).all(), "something runs past the window's right edge"


def test_paper_tables_quote_known_numbers_only(tmp_path):
    rows = []
    for opt, m in (("pso", 0.5), ("ga", 1.1), ("mpml", 0.4)):
        for k in range(2):
            r = _row("s", opt, k, m)
            r.update(group="t1", table="table1", tables=["table1", "quick"])
            rows.append(r)
    build_leaderboard(_write(tmp_path, rows), tmp_path / "out", plots=False)
    readme = (tmp_path / "out" / "README.md").read_text(encoding="utf-8")
    assert "### Table 1 — calibration of vehicle_T_camera: PSO vs GA vs SA" in readme
    table = readme.split("### Table 1", 1)[1].split("\n## ", 1)[0]
    assert "| paper (feature-space) |" in table
    line = {ln.split(" | ")[2]: ln for ln in table.splitlines() if ln.startswith("| s · t1")}
    assert line["pso"].endswith("| 0.62 ± 0.08 |") and line["ga"].endswith("| 1.52 ± 0.6 |")
    assert line["mpml"].endswith("|  |")  # nothing invented
    assert "### quick" not in readme  # a non-paper tag gets no paper-style table
    assert "<img" not in (tmp_path / "out" / "index.html").read_text(encoding="utf-8")
