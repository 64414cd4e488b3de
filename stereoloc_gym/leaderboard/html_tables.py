"""HTML of the leaderboard's tables: scrolling containers, sortable headers, the style.

Every table sits in its own horizontally scrolling container (the page never gets wider
than the window, whatever the column count); its name column stays in view while it
scrolls. A click on a header (or Enter on it) sorts the rows by that column: by the
cell's first number where it starts with one (``0.25 ± 0.03`` sorts as 0.25), else by
its text, with ``—``, ``n/a`` and empty cells last either way. :data:`SORT_SCRIPT` is
the one inline script doing it; the page loads nothing else.
"""

from __future__ import annotations

import html
from collections.abc import Sequence

from stereoloc_gym.leaderboard.tables import Table

CSS = """
*{box-sizing:border-box}
body{font-family:system-ui,-apple-system,"Segoe UI",Roboto,"DejaVu Sans",sans-serif;
margin:0 auto;max-width:1400px;padding:16px 24px;color:#1d2330;background:#fff;line-height:1.4}
@media (max-width:700px){body{padding:10px 10px}}
h1{font-size:1.7em;margin:.3em 0}h2{margin-top:1.6em;border-bottom:2px solid #d8dde6;
padding-bottom:.2em}h3{margin-top:1.2em}
.scroll{width:fit-content;max-width:100%;overflow-x:auto;margin:.6em 0;border:1px solid #e1e5ec}
.scroll:focus{outline:2px solid #7aa7e0}
table{border-collapse:separate;border-spacing:0;font-size:13px;font-variant-numeric:tabular-nums}
th,td{border-right:1px solid #d0d5de;border-bottom:1px solid #d0d5de;padding:3px 7px;
text-align:right;white-space:nowrap;background:#fff}
th{background:#eef1f6;text-align:center;cursor:pointer;user-select:none}
th[aria-sort=ascending]::after{content:" \\25B2"}th[aria-sort=descending]::after{content:" \\25BC"}
td.l{text-align:left;white-space:normal;min-width:6em;max-width:460px}td.b{font-weight:600}
.sticky{position:sticky;left:0;z-index:1;box-shadow:1px 0 0 #b8bfcc}
th.sticky{z-index:2}
tr.best td{background:#e6f4ea}tr.failed td{background:#fdecea;color:#8a1c12;text-align:left}
tr.baseline td.b{font-style:italic;font-weight:400}
.tag{font-size:11px;font-style:normal;color:#4a5262;border:1px solid #c3c9d4;border-radius:3px;
padding:0 3px;margin-left:4px}
.note,.files{font-size:12.5px;color:#4a5262;max-width:1100px}
.plots{display:grid;grid-template-columns:1fr;gap:10px;margin:.6em 0}
@media (min-width:1000px){.plots{grid-template-columns:1fr 1fr}}
figure{margin:0;border:1px solid #e1e5ec;padding:4px;background:#fafbfc;min-width:0}
figure img{width:100%;height:auto;display:block}figcaption{font-size:12px;color:#4a5262}
code,pre{background:#f3f5f8;border-radius:3px}pre{padding:8px 10px;overflow-x:auto}
ul.failed li{color:#8a1c12}
"""

SORT_SCRIPT = r"""<script>
(function () {
  "use strict";
  function cellAt(row, col) {
    var c = 0;
    for (var i = 0; i < row.cells.length; i++) {
      var span = row.cells[i].colSpan || 1;
      if (col < c + span) { return c === col ? row.cells[i] : null; }
      c += span;
    }
    return null;
  }
  function key(cell) {
    var t = cell ? cell.textContent.trim() : "";
    if (t === "" || t === "\u2014" || t === "n/a") { return [2, 0, ""]; }
    var m = /^[-+]?(\d+\.?\d*|\.\d+)([eE][-+]?\d+)?/.exec(t);
    return m ? [0, parseFloat(m[0]), t] : [1, 0, t.toLowerCase()];
  }
  function sortBy(th) {
    var table = th.closest("table"), body = table.tBodies[0];
    var col = 0, ths = th.parentNode.cells;
    for (var i = 0; i < ths.length && ths[i] !== th; i++) { col += ths[i].colSpan || 1; }
    var desc = th.getAttribute("aria-sort") === "ascending";
    for (var j = 0; j < ths.length; j++) { ths[j].removeAttribute("aria-sort"); }
    th.setAttribute("aria-sort", desc ? "descending" : "ascending");
    var rows = Array.prototype.slice.call(body.rows).map(function (r, n) {
      return { r: r, k: key(cellAt(r, col)), n: n };
    });
    rows.sort(function (a, b) {
      if (a.k[0] !== b.k[0]) { return a.k[0] - b.k[0]; }
      var d = a.k[0] === 0 ? a.k[1] - b.k[1] : a.k[2].localeCompare(b.k[2]);
      return (desc ? -d : d) || a.n - b.n;
    });
    rows.forEach(function (x) { body.appendChild(x.r); });
  }
  document.querySelectorAll("table.sortable th").forEach(function (th) {
    th.tabIndex = 0;
    th.title = "sort by this column";
    th.addEventListener("click", function () { sortBy(th); });
    th.addEventListener("keydown", function (ev) {
      if (ev.key === "Enter" || ev.key === " ") { ev.preventDefault(); sortBy(th); }
    });
  });
})();
</script>"""


def table_html(
    t: Table,
    *,
    label: str = "",
    links: Sequence[str | None] | None = None,
    baseline: Sequence[bool] | None = None,
    files: Sequence[tuple[str, str]] = (),
) -> str:
    """The table in a scrolling container, its notes and file links below.

    Args:
        t: the table; its name column is ``t.left[0]`` (bold, kept in view).
        label: the container's accessible name.
        links: per row, the page its name cell links to (``None``: no link).
        baseline: per row, whether the tracker is a baseline (italic name, a tag).
        files: ``(text, href)`` links written under the table (its CSV, LaTeX).
    """
    e = html.escape
    name_col = t.left[0] if t.left else -1

    def cls_of(i: int) -> str:
        c = ("l b" if i == name_col else "l") if i in t.left else ""
        return (c + " sticky").strip() if i == name_col else c

    sticky = ' class="sticky"'
    head = "".join(
        f'<th scope="col"{sticky if i == name_col else ""}>{e(h)}</th>'
        for i, h in enumerate(t.header)
    )
    out = [
        f'<div class="scroll" role="region" tabindex="0" aria-label="{e(label or "table")}">',
        '<table class="sortable">',
        f"<thead><tr>{head}</tr></thead>",
        "<tbody>",
    ]
    for n, (r, rcls) in enumerate(zip(t.rows, t.classes, strict=True)):
        link = links[n] if links is not None else None
        base = bool(baseline[n]) if baseline is not None else False

        def td(i: int, c: str, span: int = 1, link: str | None = link, base: bool = base) -> str:
            cls = cls_of(i)
            attrs = (f' class="{cls}"' if cls else "") + (f' colspan="{span}"' if span > 1 else "")
            body = e(c)
            if i == name_col and link:
                body = f'<a href="{e(link)}">{body}</a>'
            if i == name_col and base:
                body += '<span class="tag">baseline</span>'
            return f"<td{attrs}>{body}</td>"

        row_cls = " ".join(c for c in (rcls, "baseline" if base else "") if c)
        attr = f' class="{row_cls}"' if row_cls else ""
        k = max(i for i, c in enumerate(r) if c) if any(r) else 0
        if rcls == "failed" and k < len(r) - 1:
            cells = "".join(td(i, c) for i, c in enumerate(r[:k])) + td(k, r[k], len(r) - k)
        else:
            cells = "".join(td(i, c) for i, c in enumerate(r))
        out.append(f"<tr{attr}>{cells}</tr>")
    out.append("</tbody></table></div>")
    out += [f'<p class="note">{e(n)}</p>' for n in t.notes]
    if files:
        links_html = " · ".join(f'<a href="{e(h)}">{e(x)}</a>' for x, h in files)
        out.append(f'<p class="files">This table as {links_html}.</p>')
    return "\n".join(out) + "\n"
