"""The release files agree with each other and with what ships: one version, licences
that cover every shipped file, constraints within the declared bounds, the image recipe
running the README's command through scripts/setup.sh, and the CI helper scripts."""

from __future__ import annotations

import importlib.util
import io
import json
import re
import tarfile
import tomllib
import zipfile
from importlib import metadata
from pathlib import Path
from types import ModuleType

import pytest
from packaging.licenses import canonicalize_license_expression
from packaging.requirements import Requirement

import stereoloc_gym

REPO = Path(__file__).resolve().parents[1]
PROJECT = tomllib.loads((REPO / "pyproject.toml").read_text(encoding="utf-8"))
DATA = REPO / "scenarios" / "data"


def _script(name: str) -> ModuleType:
    """A module of scripts/ loaded from its file (scripts/ is not a package)."""
    spec = importlib.util.spec_from_file_location(name, REPO / "scripts" / f"{name}.py")
    assert spec is not None and spec.loader is not None
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


def _license_ids() -> set[str]:
    return set(re.findall(r"[A-Za-z0-9.\-+]+", PROJECT["project"]["license"])) - {"AND", "OR"}


# -- one version --------------------------------------------------------------------------


def test_version_has_one_source() -> None:
    """pyproject.toml reads the version from stereoloc_gym.__version__; the installed
    metadata, the changelog's newest released entry and CITATION.cff all name it."""
    project = PROJECT["project"]
    assert "version" not in project and "version" in project["dynamic"]
    attr = PROJECT["tool"]["setuptools"]["dynamic"]["version"]["attr"]
    assert attr == "stereoloc_gym.__version__"
    version = stereoloc_gym.__version__
    assert metadata.version("stereoloc-gym") == version
    changelog = (REPO / "CHANGELOG.md").read_text(encoding="utf-8")
    released = [h for h in re.findall(r"^## (\S+)", changelog, re.MULTILINE) if h != "Unreleased"]
    assert released[0] == version  # an "## Unreleased" section may come first
    cff = (REPO / "CITATION.cff").read_text(encoding="utf-8")
    assert re.search(r"^version: (\S+)$", cff, re.MULTILINE).group(1) == version


# -- licences -----------------------------------------------------------------------------


def test_license_expression_is_spdx_and_each_licence_has_its_file() -> None:
    expression = PROJECT["project"]["license"]
    assert canonicalize_license_expression(expression) == expression
    files = {
        p.relative_to(REPO).as_posix()
        for pattern in PROJECT["project"]["license-files"]
        for p in REPO.glob(pattern)
    }
    want = {"LICENSE"} | {f"LICENSES/{i}.txt" for i in _license_ids() - {"MIT"}}
    assert files == want
    assert "MIT License" in (REPO / "LICENSE").read_text(encoding="utf-8")
    titles = {
        "CC-BY-4.0": "Attribution 4.0 International",
        "CC-BY-NC-SA-3.0": "Attribution-NonCommercial-ShareAlike 3.0",
    }
    assert set(titles) == _license_ids() - {"MIT"}
    for ident, title in titles.items():
        assert title in (REPO / "LICENSES" / f"{ident}.txt").read_text(encoding="utf-8")


def _data_rows() -> list[tuple[list[str], str]]:
    """``(patterns, spdx)`` of each row of scenarios/data/README.md's file table."""
    rows = []
    for line in (DATA / "README.md").read_text(encoding="utf-8").splitlines():
        cells = [c.strip() for c in line.strip().strip("|").split("|")]
        if len(cells) != 5 or not cells[0].startswith("`"):
            continue
        pattern = cells[0].strip("`")
        braces = re.fullmatch(r"(.*)\{(.*)\}(.*)", pattern)
        if braces:
            head, alts, tail = braces.groups()
            patterns = [f"{head}{alt}{tail}" for alt in alts.split(",")]
        else:
            patterns = [pattern]
        rows.append((patterns, cells[4]))
    return rows


def _covers(pattern: str, rel: str) -> bool:
    return rel.startswith(pattern) if pattern.endswith("/") else rel == pattern


def test_every_shipped_data_file_has_exactly_one_licence_row() -> None:
    rows = _data_rows()
    assert len(rows) >= 6
    shipped = sorted(
        p.relative_to(DATA).as_posix()
        for p in DATA.rglob("*")
        if p.is_file() and "__pycache__" not in p.parts
    )
    assert "cityjson/delft.city.json" in shipped
    for rel in shipped:
        matching = [spdx for patterns, spdx in rows if any(_covers(p, rel) for p in patterns)]
        assert len(matching) == 1, (rel, matching)
    # every row matches a file, and names a licence of the package's expression
    for patterns, spdx in rows:
        for pattern in patterns:
            assert any(_covers(pattern, rel) for rel in shipped), pattern
        assert spdx in _license_ids(), (patterns, spdx)
    assert {spdx for _, spdx in rows} == _license_ids()


def test_every_package_data_folder_is_under_the_licensed_data_folder() -> None:
    """The only non-code package data are the scenario files (MIT) and scenarios/data."""
    data = PROJECT["tool"]["setuptools"]["package-data"]
    assert data == {
        "stereoloc_gym.scenarios": ["*.toml", "data/**/*"],
        "stereoloc_gym.scenarios.suites": ["*.toml"],
    }


# -- dependency bounds and constraints ----------------------------------------------------


def test_upper_bounds_where_the_code_relies_on_private_details() -> None:
    reqs = {
        Requirement(r).name: Requirement(r).specifier for r in PROJECT["project"]["dependencies"]
    }
    assert "0.3" not in reqs["pyrender2"] and "0.2.2" in reqs["pyrender2"]
    assert "5.0" not in reqs["embreex"] and "4.4.0.post1" in reqs["embreex"]
    assert "3.0" not in reqs["filterpy"] and "2.0.0" in reqs["filterpy"]


def test_constraints_pin_versions_inside_every_declared_bound() -> None:
    pins = _script("write_constraints").read_pins(REPO / "constraints" / "ci.txt")
    project = PROJECT["project"]
    reqs = [Requirement(r) for r in project["dependencies"]]
    for extra in ("test", "ray", "release"):
        reqs += [Requirement(r) for r in project["optional-dependencies"][extra]]
    for req in reqs:
        name = req.name.lower().replace("_", "-")
        assert name in pins, f"{name} is not pinned in constraints/ci.txt"
        assert pins[name] in req.specifier, (name, pins[name], str(req.specifier))
    assert "stereoloc-gym" not in pins


def test_constraint_differences() -> None:
    wc = _script("write_constraints")
    pinned = {"numpy": "2.4.6", "ray": "2.61.0"}
    assert wc.differences(pinned, {"numpy": "2.4.6"}, subset=True) == []
    assert wc.differences(pinned, {"numpy": "2.5.0"}, subset=True) == [
        "numpy: 2.4.6 in constraints, 2.5.0 here"
    ]
    assert wc.differences(pinned, {"numpy": "2.4.6", "evo": "1.3"}, subset=False) == [
        "evo: not pinned in constraints, 1.3 here",
        "ray: 2.61.0 in constraints, not installed here",
    ]
    text = wc.render({"numpy": "2.4.6"})
    assert text.splitlines()[-1] == "numpy==2.4.6"


# -- the image and the README's command ---------------------------------------------------


def _readme_main_command() -> str:
    readme = (REPO / "README.md").read_text(encoding="utf-8")
    quick = readme[readme.index("## Quick start") :]
    first = re.search(r"```bash\n(.*?)\n```", quick, re.DOTALL).group(1).strip()
    setup, sep, command = first.partition(" && ")
    assert setup == "bash scripts/setup.sh" and sep
    return command


def test_dockerfile_runs_setup_sh_and_the_readmes_main_command() -> None:
    text = (REPO / "Dockerfile").read_text(encoding="utf-8")
    assert re.search(r"^FROM debian:\S+$", text, re.MULTILINE)
    runs = re.findall(r"^RUN (.*?)(?<!\\)$", text, re.MULTILINE | re.DOTALL)
    assert any(r.startswith("bash scripts/setup.sh") for r in runs), runs
    cmd = re.search(r"^CMD (\[.*\])$", text, re.MULTILINE).group(1)
    assert " ".join(json.loads(cmd)) == _readme_main_command()
    ignored = (REPO / ".dockerignore").read_text(encoding="utf-8").split()
    assert {".venv", "runs", ".git"} <= set(ignored)


# -- CI helper scripts --------------------------------------------------------------------


def test_readme_snippet_is_the_readmes_with_the_search_filled() -> None:
    rs = _script("readme_snippet")
    readme = (REPO / "README.md").read_text(encoding="utf-8")
    code = rs.runnable_snippet(readme)
    compile(code, "snippet.py", "exec")
    assert "candidates = ..." not in code and "candidates = ..." in readme
    assert 'gym.make("stereoloc_gym:StereoLoc-v0"' in code
    with pytest.raises(LookupError, match="candidates"):
        rs.runnable_snippet(readme.replace("candidates = ...", "candidates = []"))
    with pytest.raises(LookupError, match="no section"):
        rs.runnable_snippet("# nothing here\n")


def _fake_dists(tmp_path: Path, version: str, expression: str, licences: list[str]) -> None:
    info = f"stereoloc_gym-{version}.dist-info"
    meta = f"Metadata-Version: 2.4\nName: stereoloc-gym\nVersion: {version}\n"
    meta += f"License-Expression: {expression}\n" + "".join(
        f"License-File: {n}\n" for n in licences
    )
    with zipfile.ZipFile(tmp_path / f"stereoloc_gym-{version}-py3-none-any.whl", "w") as zf:
        zf.writestr(f"{info}/METADATA", meta)
        zf.writestr("stereoloc_gym/scenarios/data/README.md", "x")
        for name in licences:
            zf.writestr(f"{info}/licenses/{name}", "x")
    with tarfile.open(tmp_path / f"stereoloc_gym-{version}.tar.gz", "w:gz") as tf:
        for name in [*licences, "scenarios/data/README.md", "CHANGELOG.md", "CITATION.cff"]:
            member = tarfile.TarInfo(f"stereoloc_gym-{version}/{name}")
            member.size = 1
            tf.addfile(member, io.BytesIO(b"x"))


def test_check_dist_accepts_matching_and_names_every_mismatch(tmp_path: Path) -> None:
    cd = _script("check_dist")
    version, expression, files = cd.expected()
    assert version == stereoloc_gym.__version__ and expression == PROJECT["project"]["license"]
    good = tmp_path / "good"
    good.mkdir()
    _fake_dists(good, version, expression, files)
    assert cd.problems(good) == []
    bad = tmp_path / "bad"
    bad.mkdir()
    _fake_dists(bad, version, "MIT", files[:1])
    found = cd.problems(bad)
    assert any("License-Expression 'MIT'" in line for line in found), found
    assert any("License-File ['LICENSE']" in line for line in found), found
    assert any("LICENSES/CC-BY-4.0.txt missing" in line for line in found), found
