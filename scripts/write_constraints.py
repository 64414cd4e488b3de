"""Write constraints/ci.txt: the exact versions installed in a virtual environment.

Run with the environment's own interpreter, after ``bash scripts/setup.sh`` and CI's
extra installs (``.[test,ray]``, ``build``, ``twine``)::

    .venv/bin/python scripts/write_constraints.py            # writes constraints/ci.txt
    .venv/bin/python scripts/write_constraints.py --check    # list differences, exit 1 if any

The file pins every installed distribution except stereoloc-gym itself and pip's own
tools, sorted by name; ``scripts/setup.sh`` installs with it (``-c``), so CI's default
and slow tests run these versions, and ``scripts/ci_newest.sh`` installs without it.
"""

from __future__ import annotations

import argparse
import platform
from importlib import metadata
from pathlib import Path

#: Never pinned: the project itself, and the installers a fresh venv brings.
SKIP = frozenset({"stereoloc-gym", "pip", "setuptools"})

OUT = Path(__file__).resolve().parents[1] / "constraints" / "ci.txt"


def _canonical(name: str) -> str:
    return name.lower().replace("_", "-").replace(".", "-")


def pinned_versions() -> dict[str, str]:
    """``{canonical name: version}`` of every distribution this interpreter sees on
    ``sys.path`` (the first of a name wins, as for imports), less :data:`SKIP`."""
    pins: dict[str, str] = {}
    for dist in metadata.distributions():
        name = _canonical(dist.metadata["Name"])
        if name not in SKIP and name not in pins:
            pins[name] = dist.version
    return dict(sorted(pins.items()))


def render(pins: dict[str, str]) -> str:
    """The constraints file's text: a header naming the interpreter, then one pin a line."""
    head = (
        "# The versions CI ran: written by scripts/write_constraints.py from CI's venv\n"
        f"# (Python {platform.python_version()}, {platform.system()} {platform.machine()}).\n"
        "# scripts/setup.sh installs with -c constraints/ci.txt; scripts/ci_newest.sh without.\n"
    )
    return head + "".join(f"{name}=={version}\n" for name, version in pins.items())


def read_pins(path: Path) -> dict[str, str]:
    """``{name: version}`` of a constraints file's ``name==version`` lines."""
    pins: dict[str, str] = {}
    for line in path.read_text(encoding="utf-8").splitlines():
        line = line.split("#", 1)[0].strip()
        if "==" in line:
            name, version = line.split("==", 1)
            pins[_canonical(name.strip())] = version.strip()
    return pins


def differences(pinned: dict[str, str], here: dict[str, str], subset: bool) -> list[str]:
    """One line per distribution whose version here is not the pinned one.

    Args:
        pinned: the constraints file's pins.
        here: this environment's versions.
        subset: this environment holds only part of CI's (fewer extras): pins of
            distributions not installed here are not differences.
    """
    out = [
        f"{name}: {pinned.get(name, 'not pinned')} in constraints, {version} here"
        for name, version in here.items()
        if pinned.get(name) != version
    ]
    if not subset:
        out += [
            f"{name}: {v} in constraints, not installed here"
            for name, v in pinned.items()
            if name not in here
        ]
    return sorted(out)


def main(argv: list[str] | None = None) -> int:
    """Write (or with ``--check`` compare) the constraints file; returns the exit status."""
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--out", type=Path, default=OUT, help="file to write (constraints/ci.txt)")
    p.add_argument("--check", action="store_true", help="list differences; exit 1 if any")
    p.add_argument(
        "--subset", action="store_true", help="with --check: ignore pins not installed here"
    )
    args = p.parse_args(argv)
    here = pinned_versions()
    if args.check:
        pinned = read_pins(args.out) if args.out.exists() else {}
        found = differences(pinned, here, args.subset)
        for line in found:
            print(f"write_constraints: {line}")
        return 1 if found else 0
    text = render(here)
    args.out.parent.mkdir(parents=True, exist_ok=True)
    args.out.write_text(text, encoding="utf-8")
    print(f"wrote {args.out} ({len(here)} pins)")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
