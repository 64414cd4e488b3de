"""Check built distributions against pyproject.toml: version, licences, licence files.

    python scripts/check_dist.py dist/     # the folder `python -m build` wrote

Checks that the folder holds one sdist and one wheel of the version in
``stereoloc_gym/__init__.py``; that the wheel's METADATA has the ``License-Expression``
of pyproject.toml and a ``License-File`` for each file its ``license-files`` match, with
those files in the wheel's dist-info; that the sdist holds them too, and the data
licences' README (scenarios/data/README.md). Prints one line per problem and exits 1 if
there is any (``twine check`` runs beside it for the rest of the metadata).
"""

from __future__ import annotations

import re
import sys
import tarfile
import tomllib
import zipfile
from email.parser import Parser
from pathlib import Path

REPO = Path(__file__).resolve().parents[1]


def expected() -> tuple[str, str, list[str]]:
    """``(version, license expression, licence files)`` from the source tree."""
    init = (REPO / "stereoloc_gym" / "__init__.py").read_text(encoding="utf-8")
    match = re.search(r'^__version__ = "([^"]+)"$', init, re.MULTILINE)
    version = match.group(1) if match else "?"
    project = tomllib.loads((REPO / "pyproject.toml").read_text(encoding="utf-8"))["project"]
    files = sorted(
        p.relative_to(REPO).as_posix()
        for pattern in project["license-files"]
        for p in REPO.glob(pattern)
    )
    return version, project["license"], files


def problems(dist_dir: Path) -> list[str]:
    """Every mismatch between the distributions in ``dist_dir`` and the source tree."""
    version, expression, files = expected()
    out: list[str] = []
    wheels = sorted(dist_dir.glob("stereoloc_gym-*.whl"))
    sdists = sorted(dist_dir.glob("stereoloc_gym-*.tar.gz"))
    if len(wheels) != 1 or len(sdists) != 1:
        return [f"{dist_dir}: want one wheel and one sdist, found {wheels + sdists}"]
    wheel, sdist = wheels[0], sdists[0]
    for path in (wheel, sdist):
        if not path.name.startswith(f"stereoloc_gym-{version}"):
            out.append(f"{path.name}: not version {version} (stereoloc_gym.__version__)")
    info = f"stereoloc_gym-{version}.dist-info"
    with zipfile.ZipFile(wheel) as zf:
        names = set(zf.namelist())
        meta = Parser().parsestr(zf.read(f"{info}/METADATA").decode("utf-8"))
    if meta["Version"] != version:
        out.append(f"{wheel.name}: METADATA Version {meta['Version']}, want {version}")
    if meta["License-Expression"] != expression:
        out.append(
            f"{wheel.name}: License-Expression {meta['License-Expression']!r}, want {expression!r}"
        )
    if meta["License"] is not None:
        out.append(f"{wheel.name}: a free-text License field beside the expression")
    declared = sorted(meta.get_all("License-File") or [])
    if declared != files:
        out.append(f"{wheel.name}: License-File {declared}, want {files}")
    for name in files:
        if f"{info}/licenses/{name}" not in names:
            out.append(f"{wheel.name}: {info}/licenses/{name} missing")
    if "stereoloc_gym/scenarios/data/README.md" not in names:
        out.append(f"{wheel.name}: stereoloc_gym/scenarios/data/README.md missing")
    with tarfile.open(sdist) as tf:
        members = {m.name.split("/", 1)[1] for m in tf.getmembers() if "/" in m.name}
    for name in [*files, "scenarios/data/README.md", "CHANGELOG.md", "CITATION.cff"]:
        if name not in members:
            out.append(f"{sdist.name}: {name} missing")
    return out


def main(argv: list[str]) -> int:
    """Print every problem with the distributions in ``argv[0]``; 1 if any."""
    if len(argv) != 1:
        print("usage: check_dist.py DIST_DIR", file=sys.stderr)
        return 2
    found = problems(Path(argv[0]))
    for line in found:
        print(f"check_dist: {line}", file=sys.stderr)
    if not found:
        print(f"check_dist: {argv[0]}: version, licence expression and licence files agree")
    return 1 if found else 0


if __name__ == "__main__":
    raise SystemExit(main(sys.argv[1:]))
