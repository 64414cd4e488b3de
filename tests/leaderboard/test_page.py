"""The leaderboard page through the real builder: escaping, drill-down pages and their
files, CSV / LaTeX tables, the cross-scenario summary, the anytime plot, baselines; in
headless Chromium (slow): the layout at 800 and 1600 px and sorting by a header."""

from __future__ import annotations

import csv
import html
import io
import json
import re
import shutil
import subprocess
import tempfile
from pathlib import Path

import numpy as np
import pytest
from PIL import Image

from stereoloc_gym.bench.results import dumps_line, format_tum
from stereoloc_gym.errors import ExistingOutputError
from stereoloc_gym.leaderboard.build import build_leaderboard
from stereoloc_gym.leaderboard.cells import MARKER
from stereoloc_gym.leaderboard.tables import Table, latex_escape, table_csv, table_latex

CHROMIUM = "/usr/bin/chromium"
FRAMES = 12


def _row(opt: str, seed: int, level: float, *, scenario: str = "s", overrides=None,
         status: str = "ok", **extra) -> dict:  # fmt: skip
    summary = None
    if status == "ok":
        summary = {
            "frames": FRAMES, "mean_translation_m": level, "rmse_translation_m": level,
            "mean_rotation_deg": level, "mean_feature_space": level, "diverged": False,
            "mean_translation_m_outage": None, "ms_per_frame": 10.0 + seed,
            "evaluations_per_frame": 100.0, "recall_0.5m_5deg": 1.0 - level / 2,
            "success": True,
        }  # fmt: skip
    ov = overrides or {}
    tag = "-".join(f"{k}{v}" for k, v in sorted(ov.get("tracker", {}).items()))
    row = {
        "cell_id": f"{scenario}-{opt}-s{seed}" + (f"-{tag}" if tag else ""), "suite": "t",
        "group": "g", "table": "", "tables": [], "dataset": "", "scenario": scenario,
        "optimizer": opt, "seed": seed, "overrides": ov, "optimizer_params": {},
        "status": status, "error": None if status == "ok" else "ValueError: bad",
        "summary": summary, "wall_time_s": 1.0, "finished_at": "x", "executor": "inline",
        "versions": {},
    }  # fmt: skip
    row.update(extra)
    return row


def _records(seed: int, level: float) -> list[dict]:
    recs = []
    for k in range(FRAMES):
        mode = "bootstrap" if k < 2 else ("reinit" if k in (7, 8) else "track")
        err = level * (1 + 0.1 * k) + 0.01 * seed
        recs.append({"frame": k, "t_s": 0.1 * k, "mode": mode, "gnss_valid": not 4 <= k < 8,
                     "translation_m": err, "rotation_deg": 0.1})  # fmt: skip
    return recs


def _write_run(d: Path, rows: list[dict], *, trajectories: bool = True) -> Path:
    """results.jsonl, steps.jsonl and TUM files of ``rows`` in ``d``; a KITTI file for
    the first ok cell."""
    d.mkdir(parents=True, exist_ok=True)
    (d / "results.jsonl").write_text("".join(dumps_line(r) for r in rows), encoding="utf-8")
    ok = [r for r in rows if r["status"] == "ok"]
    steps = [
        {
            "cell_id": r["cell_id"],
            "records": _records(r["seed"], r["summary"]["mean_translation_m"]),
        }
        for r in ok
    ]
    (d / "steps.jsonl").write_text("".join(dumps_line(s) for s in steps), encoding="utf-8")
    if trajectories:
        traj = d / "trajectories"
        traj.mkdir(exist_ok=True)
        t = 0.1 * np.arange(FRAMES)
        poses = np.tile(np.eye(4), (FRAMES, 1, 1))
        poses[:, 0, 3] = np.arange(FRAMES)
        for r in ok:
            (traj / f"{r['cell_id']}.gt.tum").write_text(format_tum(t, poses))
            est = poses.copy()
            est[:, 1, 3] = 0.1 * r["seed"]
            (traj / f"{r['cell_id']}.est.tum").write_text(format_tum(t, est))
        if ok:
            (traj / f"{ok[0]['cell_id']}.est.kitti.txt").write_text("1 0 0 0 0 1 0 0 0 0 1 0\n")
    return d / "results.jsonl"


def _levels_rows() -> list[dict]:
    rows = [_row(o, k, m + 0.01 * k) for o, m in (("good", 0.2), ("mid", 0.5)) for k in range(2)]
    rows += [_row("base", k, 0.8, baseline=True) for k in range(2)]
    rows.append(_row("broken", 0, 0.0, status="failed"))
    return rows


# --------------------------------------------------------------------------- tables


def test_table_csv_round_trips_awkward_cells():
    t = Table(["a,b", 'q"'], [["1, 2", 'say "x"'], ["line\nbreak", "—"]], ["", ""], [])
    text = table_csv(t)
    assert list(csv.reader(io.StringIO(text, newline=""))) == [t.header, *t.rows]
    assert text.endswith("\r\n")


def test_table_latex_escapes_every_special_character():
    specials = "_ % & # $ { } ~ ^ \\"
    out = latex_escape(specials)
    for ch in "_%&#${}":
        assert f"\\{ch}" in out
    assert r"\textasciitilde{}" in out and r"\textasciicircum{}" in out
    assert r"\textbackslash{}" in out and "\\\\" not in out
    t = Table(["rank", "tracker_name", "x ± s"], [["1", "a&b", "0.1 ± 0.2"]], [""], [], left=(1,))
    tex = table_latex(t)
    assert tex.startswith("\\begin{tabular}{rlr}\n\\toprule\n")
    assert "rank & tracker\\_name & x $\\pm$ s \\\\" in tex
    assert "1 & a\\&b & 0.1 $\\pm$ 0.2 \\\\" in tex and tex.endswith("\\end{tabular}\n")


def test_build_writes_csv_and_latex_of_every_table_linked_from_both_pages(tmp_path):
    out = tmp_path / "lb"
    build_leaderboard(_write_run(tmp_path / "run", _levels_rows()), out, plots=False)
    names = sorted(p.name for p in (out / "tables").iterdir())
    assert names == sorted(
        [MARKER] + [f"{k}.{x}" for k in ("overview", "s-g") for x in ("csv", "tex")]
    )
    rows = list(csv.reader(io.StringIO((out / "tables" / "s-g.csv").read_text(), newline="")))
    assert rows[0][:2] == ["rank", "tracker"]
    assert [r[1] for r in rows[1:]] == ["good", "mid", "base", "broken"]
    index = (out / "index.html").read_text(encoding="utf-8")
    readme = (out / "README.md").read_text(encoding="utf-8")
    for key in ("overview", "s-g"):
        for x in ("csv", "tex"):
            assert f'href="tables/{key}.{x}"' in index and f"(tables/{key}.{x})" in readme


# --------------------------------------------------------------------------- escaping


def test_names_from_results_are_escaped_in_markdown(tmp_path):
    evil = "<script>alert(1)</script>|*x*_y_`z`"
    rows = [_row(evil, k, 0.3, cell_id=f"evil-s{k}") for k in range(2)]
    rows += [_row("ok", k, 0.5) for k in range(2)]
    rows.append(_row(evil, 9, 0.0, status="failed", error="<b>bad</b> | `boom`", cell_id="e-s9"))
    rows[0]["scenario"] = rows[1]["scenario"] = "s<i>"
    out = tmp_path / "lb"
    build_leaderboard(_write_run(tmp_path / "run", rows), out, plots=False)
    readme = (out / "README.md").read_text(encoding="utf-8")
    assert "<script" not in readme and "<b>" not in readme and "<i>" not in readme
    escaped = r"&lt;script&gt;alert(1)&lt;/script&gt;\|\*x\*\_y\_\`z\`"
    assert f"| 1 | {escaped} | 2 |" in readme
    assert "## s&lt;i&gt; · g" in readme
    assert r"&lt;b&gt;bad&lt;/b&gt; \| \`boom\`" in readme
    index = (out / "index.html").read_text(encoding="utf-8")
    assert "<script>alert" not in index and "&lt;script&gt;alert(1)" in index
    for p in (out / "cells").rglob("*.html"):
        assert "<script>alert" not in p.read_text(encoding="utf-8")


# --------------------------------------------------------------------------- drill-down


def test_drill_down_pages_link_existing_copies_of_the_cell_files(tmp_path):
    run = tmp_path / "run"
    rows = _levels_rows()
    rows[0]["summary"]["evaluations_per_frame"] = None  # a tracker counting none
    del rows[1]["summary"]["recall_0.5m_5deg"]  # an older row: the key is absent
    out = tmp_path / "lb"
    build_leaderboard(_write_run(run, rows), out)
    index = (out / "index.html").read_text(encoding="utf-8")
    for opt in ("good", "mid", "base", "broken"):
        assert f'<a href="cells/s-g/{opt}.html">{opt}</a>' in index
    page = (out / "cells" / "s-g" / "good.html").read_text(encoding="utf-8")
    hrefs = re.findall(r'(?:href|src)="([^"#]+)"', page)
    local = [h for h in hrefs if not h.startswith("../")]
    assert "good_seeds.png" in local
    for h in local:
        assert (out / "cells" / "s-g" / h).is_file(), h
    for r in rows[:2]:
        cid = r["cell_id"]
        for suffix in (".est.tum", ".gt.tum"):
            copy = out / "cells" / "s-g" / f"{cid}{suffix}"
            assert copy.read_bytes() == (run / "trajectories" / f"{cid}{suffix}").read_bytes()
            assert f'href="{cid}{suffix}"' in page
        assert json.loads((out / "cells" / "s-g" / f"{cid}.json").read_text()) == r
    kitti = f"{rows[0]['cell_id']}.est.kitti.txt"
    assert f'href="{kitti}"' in page and (out / "cells" / "s-g" / kitti).is_file()
    assert f"{rows[1]['cell_id']}.est.kitti.txt" not in page  # only what exists
    # per-seed values: n/a for a None evaluation count, — for an absent key
    seed_rows = re.findall(r"<tr[^>]*>(.*?)</tr>", page.split("<tbody>", 1)[1])
    cells0 = [
        html.unescape(re.sub(r"<[^>]+>", "", c))
        for c in re.findall(r"<td[^>]*>(.*?)</td>", seed_rows[0])
    ]
    cells1 = [
        html.unescape(re.sub(r"<[^>]+>", "", c))
        for c in re.findall(r"<td[^>]*>(.*?)</td>", seed_rows[1])
    ]
    assert cells0[:3] == ["0", "ok", "0.900"] and cells0[-1] == "n/a"
    assert cells1[:3] == ["1", "ok", "—"] and cells1[-1] == "100"
    assert cells0[3:6] == ["—", "—", "yes"]  # the other recalls: not in these rows
    assert "../../index.html#s-g" in page
    with Image.open(out / "cells" / "s-g" / "good_seeds.png") as im:
        a = np.asarray(im.convert("L"), dtype=np.float64)
    assert a.shape[0] > 300 and a.std() > 5
    broken = (out / "cells" / "s-g" / "broken.html").read_text(encoding="utf-8")
    assert 'class="failed"' in broken and "failed: ValueError: bad" in broken
    assert "(cells/s-g/good.html)" in (out / "README.md").read_text(encoding="utf-8")


def test_cells_and_tables_are_the_same_for_the_same_inputs(tmp_path):
    results = _write_run(tmp_path / "run", _levels_rows())
    a, b = tmp_path / "a", tmp_path / "nested" / "b"
    build_leaderboard(results, a, plots=False)
    build_leaderboard(results, b, plots=False)
    files = sorted(p.relative_to(a) for p in a.rglob("*") if p.is_file())
    assert files == sorted(p.relative_to(b) for p in b.rglob("*") if p.is_file())
    assert any(f.parts[0] == "cells" for f in files) and any(f.parts[0] == "tables" for f in files)
    for f in files:
        assert (a / f).read_bytes() == (b / f).read_bytes(), f


def test_rebuild_replaces_cells_but_refuses_a_foreign_folder(tmp_path):
    results = _write_run(tmp_path / "run", _levels_rows())
    out = tmp_path / "lb"
    build_leaderboard(results, out, plots=False)
    stale = out / "cells" / "old-group"
    stale.mkdir()
    build_leaderboard(results, out, plots=False)
    assert not stale.exists() and (out / "cells" / "s-g" / "good.html").is_file()
    other = tmp_path / "lb2"
    (other / "cells").mkdir(parents=True)
    (other / "cells" / "mine.txt").write_text("keep")
    with pytest.raises(ExistingOutputError, match="cells exists and is not a leaderboard"):
        build_leaderboard(results, other, plots=False)
    assert (other / "cells" / "mine.txt").read_text() == "keep"
    (other / "cells" / MARKER).write_text("")
    (other / "tables").mkdir()
    with pytest.raises(ExistingOutputError, match="tables exists and is not a leaderboard"):
        build_leaderboard(results, other, plots=False)
    assert (other / "cells" / "mine.txt").read_text() == "keep"


def test_cli_reports_a_foreign_cells_folder_in_one_line(tmp_path, capsys):
    from stereoloc_gym.cli import main

    results = _write_run(tmp_path / "run", _levels_rows())
    (tmp_path / "lb" / "cells").mkdir(parents=True)
    assert main(["leaderboard", str(results), "--out", str(tmp_path / "lb")]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and err[0].startswith("stereoloc: error: ")
    assert "cells exists and is not a leaderboard build's" in err[0]
    assert sorted(p.name for p in (tmp_path / "lb").iterdir()) == ["cells"]  # nothing written


def test_baseline_is_marked(tmp_path):
    out = tmp_path / "lb"
    build_leaderboard(_write_run(tmp_path / "run", _levels_rows()), out, plots=False)
    index = (out / "index.html").read_text(encoding="utf-8")
    row = next(ln for ln in index.splitlines() if '<a href="cells/s-g/base.html">' in ln)
    assert row.startswith('<tr class="baseline">') and '<span class="tag">baseline</span>' in row
    good = next(ln for ln in index.splitlines() if '<a href="cells/s-g/good.html">' in ln)
    assert "baseline" not in good
    assert "[base](cells/s-g/base.html) (baseline)" in (out / "README.md").read_text()


# --------------------------------------------------------------------------- summary, anytime


def test_cross_scenario_summary_on_the_page(tmp_path):
    rows = []
    for scen, levels in (("a", {"p": 0.2, "q": 0.6}), ("b", {"p": 0.9, "q": 0.4}),
                         ("c", {"p": 0.1, "q": 0.8})):  # fmt: skip
        rows += [_row(o, k, m, scenario=scen) for o, m in levels.items() for k in range(2)]
    out = tmp_path / "lb"
    build_leaderboard(_write_run(tmp_path / "run", rows), out, plots=False)
    readme = (out / "README.md").read_text(encoding="utf-8")
    part = readme.split("## Across scenarios", 1)[1].split("\n## ", 1)[0]
    assert "| 1 | p | 1.33 | 2 |" in part and "| 2 | q | 1.67 | 1 |" in part
    assert "over the 3 groups" in part
    assert "| p | — | 2/3 |" in part and "| q | 1/3 | — |" in part
    assert (out / "tables" / "summary-rank.csv").is_file()
    assert (out / "tables" / "summary-wins.tex").is_file()
    assert '<h2 id="across-scenarios">' in (out / "index.html").read_text(encoding="utf-8")


def test_no_summary_without_the_primary_metric(tmp_path):
    rows = _levels_rows()
    for r in rows:
        (r["summary"] or {}).pop("recall_0.5m_5deg", None)
    out = tmp_path / "lb"
    build_leaderboard(_write_run(tmp_path / "run", rows), out, plots=False)
    assert "Across scenarios" not in (out / "README.md").read_text(encoding="utf-8")
    assert not (out / "tables" / "summary-rank.csv").exists()


def test_anytime_plot_of_a_budget_sweep(tmp_path):
    rows = []
    for b in (25, 100, 1000):
        for o, m in (("p", 1.0), ("q", 1.4)):
            rows += [_row(o, k, m / (1 + b / 100), overrides={"tracker": {"budget": b}})
                     for k in range(2)]  # fmt: skip
    out = tmp_path / "lb"
    build_leaderboard(_write_run(tmp_path / "run", rows, trajectories=False), out)
    readme = (out / "README.md").read_text(encoding="utf-8")
    assert "## Anytime: the primary metric against the budget" in readme
    assert "| tracker | budget 25 | budget 100 | budget 1000 |" in readme
    index = (out / "index.html").read_text(encoding="utf-8")
    png = re.findall(r'<img src="([^"]+_anytime\.png)"', index)
    assert png == ["t-s-g-budget_anytime.png"]
    with Image.open(out / png[0]) as im:
        assert np.asarray(im.convert("L"), dtype=np.float64).std() > 5
    (out / png[0]).unlink()  # a rebuild without the sweep removes its stale plot
    (out / "stale-budget_anytime.png").write_bytes(b"x")
    build_leaderboard(_write_run(tmp_path / "run2", _levels_rows(), trajectories=False), out)
    assert not (out / "stale-budget_anytime.png").exists()
    assert "Anytime" not in (out / "README.md").read_text(encoding="utf-8")


# --------------------------------------------------------------------------- in a browser

#: Injected into a copy of a page: on load, writes layout facts into the title.
PROBE = """<script>
window.addEventListener("load", function () {
  var de = document.documentElement, vw = de.clientWidth;
  var facts = {vw: vw, docw: de.scrollWidth, tables: [], figs: []};
  document.querySelectorAll("table").forEach(function (t) {
    var el = t.parentElement, box = null;
    while (el && el !== document.body) {
      if (getComputedStyle(el).overflowX !== "visible") { box = el; break; }
      el = el.parentElement;
    }
    var r = t.getBoundingClientRect(), b = box ? box.getBoundingClientRect() : r;
    facts.tables.push({right: r.right, left: r.left, box_left: b.left, box_right: b.right,
                       overflow: box ? getComputedStyle(box).overflowX : "visible"});
  });
  document.querySelectorAll("figure img").forEach(function (i) {
    var r = i.getBoundingClientRect();
    facts.figs.push({left: Math.round(r.left), w: r.width,
                     loaded: i.complete && i.naturalWidth > 0});
  });
  document.title = "PROBE " + JSON.stringify(facts);
});
</script>"""

#: Sorts the ranked table of group s-g by "mean trans. m" twice and by "optimizer", recording
#: the name column after each click.
SORT_PROBE = """<script>
window.addEventListener("load", function () {
  var table = document.querySelector("#s-g ~ .scroll table.sortable");
  var ths = table.tHead.rows[0].cells, col = 0, name = 1, got = [];
  for (var i = 0; i < ths.length; i++) { if (/^mean trans/.test(ths[i].textContent)) col = i; }
  function names() { return Array.prototype.map.call(table.tBodies[0].rows, function (r) {
    return r.cells[name].textContent.replace("baseline", "").trim(); }); }
  ths[col].click(); got.push(names());
  ths[col].click(); got.push(names());
  ths[name].click(); got.push(names());
  document.title = "PROBE " + JSON.stringify(got);
});
</script>"""


def _dom_probe(page: Path, probe: str, width: int) -> object:
    copy = page.with_name("probe_" + page.name)
    copy.write_text(
        page.read_text(encoding="utf-8").replace("</body>", probe + "</body>"), encoding="utf-8"
    )
    with tempfile.TemporaryDirectory() as profile:
        cmd = [
            CHROMIUM, "--headless", "--no-sandbox", "--disable-gpu", "--no-first-run",
            "--disable-background-networking", "--disable-component-update", "--disable-sync",
            f"--user-data-dir={profile}", f"--window-size={width},1800", "--hide-scrollbars",
            "--virtual-time-budget=10000", "--dump-dom", copy.as_uri(),
        ]  # fmt: skip
        out = subprocess.run(cmd, check=True, capture_output=True, text=True, timeout=120).stdout
    copy.unlink()
    m = re.search(r"<title>PROBE (.*?)</title>", out, flags=re.S)
    assert m, f"the probe did not run at {width} px"
    return json.loads(html.unescape(m.group(1)))


def layout_problems(facts: dict) -> list[str]:
    """What is wrong with a page's layout facts (from :data:`PROBE`): anything wider
    than the window, a table running past the window outside a scrolling container,
    plots not in one column under 1000 px and two above, or narrower than 480 px."""
    vw, bad = facts["vw"], []
    if facts["docw"] > vw + 1:
        bad.append(f"the page is {facts['docw']} px wide in a {vw} px window")
    for i, t in enumerate(facts["tables"]):
        scrolls = t["overflow"] in ("auto", "scroll")
        if not scrolls and (t["right"] > vw + 1 or t["left"] < -1):
            bad.append(f"table {i} runs past the window ({t['right']:.0f} px) unscrollable")
        if scrolls and t["box_right"] > vw + 1:
            bad.append(f"table {i}'s scroll container runs past the window")
    columns = len({f["left"] for f in facts["figs"]})
    want = 1 if vw < 1000 else 2
    if facts["figs"] and columns != min(want, len(facts["figs"])):
        bad.append(f"plots in {columns} columns at {vw} px, not {want}")
    bad += [
        f"plot {i} is {f['w']:.0f} px wide" for i, f in enumerate(facts["figs"]) if f["w"] < 480
    ]
    bad += [f"plot {i} did not load" for i, f in enumerate(facts["figs"]) if not f["loaded"]]
    return bad


@pytest.fixture(scope="module")
def wide_page(tmp_path_factory) -> Path:
    """A leaderboard with a 12+ column ranked table, plots and a drill-down page."""
    d = tmp_path_factory.mktemp("wide")
    build_leaderboard(_write_run(d / "run", _levels_rows()), d / "lb")
    return d / "lb"


@pytest.mark.slow
@pytest.mark.parametrize("width", [800, 1600])
def test_layout_at_800_and_1600_px(wide_page, width):
    if not Path(CHROMIUM).exists():
        pytest.skip(f"{CHROMIUM} not installed (apt-get install -y chromium)")
    for page in (wide_page / "index.html", wide_page / "cells" / "s-g" / "good.html"):
        facts = _dom_probe(page, PROBE, width)
        assert facts["vw"] == width
        assert len(facts["tables"]) >= 1
        assert layout_problems(facts) == [], page
    # the check fails on a page whose tables do not scroll and whose plots stay in two
    # columns (the layout before the scrolling containers)
    old = wide_page.parent / "old"
    shutil.copytree(wide_page, old, dirs_exist_ok=True)
    text = (old / "index.html").read_text(encoding="utf-8")
    text = text.replace("overflow-x:auto;margin:.6em 0", "margin:.6em 0")
    text = text.replace("grid-template-columns:1fr;gap", "grid-template-columns:1fr 1fr;gap")
    (old / "index.html").write_text(text, encoding="utf-8")
    problems = layout_problems(_dom_probe(old / "index.html", PROBE, width))
    if width == 800:
        assert any("unscrollable" in p for p in problems), problems
        assert any("columns" in p for p in problems), problems


@pytest.mark.slow
def test_headers_sort_the_rows(wide_page):
    if not Path(CHROMIUM).exists():
        pytest.skip(f"{CHROMIUM} not installed (apt-get install -y chromium)")
    asc, desc, by_name = _dom_probe(wide_page / "index.html", SORT_PROBE, 1600)
    # "0.205 ± 0.007" sorts by its first number; the failed row ("—") stays last
    assert asc == ["good", "mid", "base", "broken"]
    assert desc == ["base", "mid", "good", "broken"]
    assert by_name == ["base", "broken", "good", "mid"]
