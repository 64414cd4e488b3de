"""The table type and the cell formatting shared by every leaderboard table."""

from __future__ import annotations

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

