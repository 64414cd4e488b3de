"""Print the README's usage snippet ("Using the environment") as a runnable script.

The snippet leaves the search to the reader (``candidates = ...``); this fills that one
line with 16 poses around the GNSS-INS pose, or the last estimate in an outage (the
centre and 15 drawn by a seeded generator), and changes nothing else, so a snippet
edited in the README is what CI runs::

    python scripts/readme_snippet.py > snippet.py && python snippet.py

Exits with 1, naming what it missed, if the README has no such section, no Python block
in it, or no ``candidates = ...`` line.
"""

from __future__ import annotations

import re
import sys
from pathlib import Path

README = Path(__file__).resolve().parents[1] / "README.md"
SECTION = "## Using the environment"
PLACEHOLDER = re.compile(r"^(?P<indent>\s*)candidates = \.\.\.(?P<rest>.*)$", re.MULTILINE)
FILL = (
    "{indent}centre = prior.gnss_world_T_vehicle if prior.gnss_valid else prior.world_T_vehicle\n"
    "{indent}rng = np.random.default_rng(prior.frame)\n"
    "{indent}candidates = np.repeat(centre[None], 16, axis=0)  # (N, 4, 4)\n"
    "{indent}candidates[1:, :2, 3] += rng.normal(0.0, 0.3, (15, 2))"
)


def runnable_snippet(readme: str) -> str:
    """The first ``python`` block of the README's usage section, its placeholder filled.

    Args:
        readme: the README's text.

    Returns:
        The script's source, ``import numpy as np`` first.

    Raises:
        LookupError: the section, its Python block or the placeholder line is missing.
    """
    start = readme.find(SECTION)
    if start < 0:
        raise LookupError(f"README.md: no section {SECTION!r}")
    block = re.search(r"```python\n(.*?)```", readme[start:], re.DOTALL)
    if block is None:
        raise LookupError(f"README.md: no ```python block in {SECTION!r}")
    code, n = PLACEHOLDER.subn(lambda m: FILL.format(**m.groupdict()), block.group(1), count=1)
    if n != 1:
        raise LookupError(f"README.md: no 'candidates = ...' line in {SECTION!r}")
    return "import numpy as np\n" + code


def main() -> int:
    """Print the runnable snippet; 1 with a message on stderr if it cannot be made."""
    try:
        sys.stdout.write(runnable_snippet(README.read_text(encoding="utf-8")))
    except LookupError as exc:
        print(f"readme_snippet: {exc}", file=sys.stderr)
        return 1
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
