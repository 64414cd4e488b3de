"""The table type and the cell formatting shared by every leaderboard table."""

from __future__ import annotations

import csv
import io
import math
from dataclasses import dataclass
from typing import Any


def fmt(x: float, digits: int = 3) -> str:
    return "—" if not math.isfinite(x) else f"{x:.{digits}f}"


def first_line(err: Any) -> str:
    lines = [ln.strip() for ln in str(err or "").splitlines() if ln.strip()]
    return lines[0] if lines else "(no error message)"


@dataclass
class Table:
    """A rendered-agnostic table: header, rows of strings, a CSS class per row, notes."""

    header: list[str]
    rows: list[list[str]]
    classes: list[str]
    notes: list[str]
    left: tuple[int, ...] = (1,)  # text (left-aligned) columns; the first of them bold


def table_csv(t: Table) -> str:
    """The table as CSV (RFC 4180: comma-separated, ``\\r\\n`` line ends, fields with a
    comma, quote or line break quoted); the notes are not part of it."""
    buf = io.StringIO()
    w = csv.writer(buf, lineterminator="\r\n")
    w.writerow(t.header)
    w.writerows(t.rows)
    return buf.getvalue()


_LATEX_ESCAPES = {
    "\\": r"\textbackslash{}", "&": r"\&", "%": r"\%", "$": r"\$", "#": r"\#", "_": r"\_",
    "{": r"\{", "}": r"\}", "~": r"\textasciitilde{}", "^": r"\textasciicircum{}",
}  # fmt: skip
_LATEX_UNICODE = {"±": r"$\pm$", "—": "---", "–": "--", "†": r"$\dagger$", "α": r"$\alpha$"}


def latex_escape(s: str) -> str:
    """``s`` as LaTeX text: the ten special characters escaped, ± — – † α spelled out."""
    out = "".join(_LATEX_ESCAPES.get(ch, ch) for ch in str(s))
    for k, v in _LATEX_UNICODE.items():
        out = out.replace(k, v)
    return out.replace("\n", " ")


def table_latex(t: Table) -> str:
    """The table as a LaTeX ``tabular`` (booktabs rules), every cell escaped.

    Text columns (``t.left``) are left-aligned, the others right-aligned; a failed row
    keeps its cells (empty ones stay empty). Needs ``\\usepackage{booktabs}``.
    """
    spec = "".join("l" if i in t.left else "r" for i in range(len(t.header)))
    lines = [f"\\begin{{tabular}}{{{spec}}}", "\\toprule"]
    lines.append(" & ".join(latex_escape(h) for h in t.header) + r" \\")
    lines.append("\\midrule")
    for r in t.rows:
        cells = list(r) + [""] * (len(t.header) - len(r))
        lines.append(" & ".join(latex_escape(c) for c in cells) + r" \\")
    lines += ["\\bottomrule", "\\end{tabular}"]
    return "\n".join(lines) + "\n"
