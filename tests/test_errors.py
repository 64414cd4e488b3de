"""One error root: every exception class of the package derives from StereoLocError.

The walk imports every module of ``stereoloc_gym`` and of the packages installed into it
from elsewhere in the repository (``[tool.setuptools.package-dir]`` of pyproject.toml:
``stereoloc_gym.optimizers``, ...), skipping the deprecated 0.1 alias modules, which
only re-export.
"""

from __future__ import annotations

import ast
import importlib
import inspect
import os
import pkgutil
import tomllib
from pathlib import Path

import pytest

from stereoloc_gym.config.outputs import OutputPathError, check_output_path
from stereoloc_gym.errors import MissingDependencyError, MissingFileError, StereoLocError

REPO = Path(__file__).resolve().parents[1]

#: The deprecated 0.1 paths: aliases of modules the walk visits under their new names.
DEPRECATED = ("stereoloc_gym.env", "stereoloc_gym.scenario", "stereoloc_gym.logs")


def _deprecated(name: str) -> bool:
    return any(name == d or name.startswith(d + ".") for d in DEPRECATED)


def _roots() -> list[str]:
    with open(REPO / "pyproject.toml", "rb") as fh:
        mapped = tomllib.load(fh)["tool"]["setuptools"].get("package-dir", {})
    return ["stereoloc_gym", *sorted(k for k in mapped if k.startswith("stereoloc_gym."))]


def _walk() -> dict[str, object]:
    """Every module of the package, by name, imported."""
    found: dict[str, object] = {}

    def visit(name: str) -> None:
        if name in found or _deprecated(name):
            return
        module = importlib.import_module(name)
        found[name] = module
        for info in pkgutil.iter_modules(getattr(module, "__path__", []), name + "."):
            visit(info.name)

    for root in _roots():
        visit(root)
    return found


MODULES = _walk()


def _defined_exceptions() -> dict[str, type[BaseException]]:
    """``module.Class`` -> class, for every exception class defined at module level."""
    out = {}
    for name, module in MODULES.items():
        for attr, obj in vars(module).items():
            if (
                inspect.isclass(obj)
                and issubclass(obj, Exception)
                and not issubclass(obj, Warning)  # warnings are issued, not raised
                and obj.__module__ == name
            ):
                out[f"{name}.{attr}"] = obj
    return out


def test_walk_sees_the_whole_package() -> None:
    for name in (
        "stereoloc_gym.cli",
        "stereoloc_gym.errors",
        "stereoloc_gym.world.cityjson",
        "stereoloc_gym.bench.results",
        "stereoloc_gym.optimizers.registry",
        "stereoloc_gym.optimizers.external",
    ):
        assert name in MODULES
    assert not any(_deprecated(n) for n in MODULES)
    assert len(_defined_exceptions()) >= 20  # ScenarioError ... PluginLoadError


def test_every_exception_derives_from_stereoloc_error() -> None:
    stray = [
        f"{qual} (bases: {', '.join(b.__name__ for b in cls.__bases__)})"
        for qual, cls in sorted(_defined_exceptions().items())
        if not issubclass(cls, StereoLocError)
    ]
    assert not stray, (
        "exception classes outside the error root; derive them from "
        "stereoloc_gym.errors.StereoLocError (keep the builtin as a second base): "
        + "; ".join(stray)
    )


def test_builtin_bases_are_kept() -> None:
    from stereoloc_gym.bench.results import OutputLockedError
    from stereoloc_gym.config.schema import ScenarioError
    from stereoloc_gym.optimizers import OptimizerError, PluginLoadError, UnknownOptimizerError

    assert issubclass(ScenarioError, ValueError)
    assert issubclass(OutputLockedError, RuntimeError)
    assert issubclass(OptimizerError, RuntimeError)
    assert issubclass(PluginLoadError, ImportError)
    assert issubclass(UnknownOptimizerError, KeyError)
    assert issubclass(UnknownOptimizerError, ValueError)
    assert issubclass(MissingDependencyError, ImportError)
    assert issubclass(MissingFileError, FileNotFoundError)
    assert issubclass(OutputPathError, OSError)


def _source_dirs() -> dict[str, Path]:
    """Package name -> the directory its files are in (``stereoloc_gym.optimizers`` ->
    ``optimizers/``)."""
    with open(REPO / "pyproject.toml", "rb") as fh:
        mapped = tomllib.load(fh)["tool"]["setuptools"].get("package-dir", {})
    dirs = {"stereoloc_gym": REPO / "stereoloc_gym"}
    dirs.update({k: REPO / d for k, d in mapped.items() if k.startswith("stereoloc_gym.")})
    return dirs


def _source_files() -> list[tuple[str, Path]]:
    """``(module name, file)`` of every Python file of the package."""
    out = []
    for package, d in _source_dirs().items():
        for path in sorted(d.rglob("*.py")):
            parts = path.relative_to(d).with_suffix("").parts
            if parts[-1] == "__init__":
                parts = parts[:-1]
            out.append((".".join((package, *parts)), path))
    return out


def test_no_error_class_escapes_the_walk() -> None:
    """An error class nested in a function or a class, or in a module the walk skips,
    is flagged: every ``class ...Error`` statement must be one the walk checked."""
    checked = set(_defined_exceptions())
    statements = []
    for module, path in _source_files():
        tree = ast.parse(path.read_text(encoding="utf-8"))
        top = {n.name for n in tree.body if isinstance(n, ast.ClassDef)}
        for node in ast.walk(tree):
            if isinstance(node, ast.ClassDef) and node.name.endswith(("Error", "Exception")):
                nested = node.name not in top
                statements.append((module, node.name, nested, path.relative_to(REPO)))
    assert len(statements) >= 20
    missed = [
        f"{rel}: class {name}" + (" (nested)" if nested else "")
        for module, name, nested, rel in statements
        if nested or f"{module}.{name}" not in checked
    ]
    assert not missed, "error classes the import walk does not check: " + "; ".join(missed)


def test_optimizers_import_only_the_error_root() -> None:
    """``stereoloc_gym.optimizers`` sits beside core: of the package it imports only
    itself and :mod:`stereoloc_gym.errors`."""
    bad = []
    for module, path in _source_files():
        if not module.startswith("stereoloc_gym.optimizers"):
            continue
        for node in ast.walk(ast.parse(path.read_text(encoding="utf-8"))):
            names = [a.name for a in node.names] if isinstance(node, ast.Import) else []
            if isinstance(node, ast.ImportFrom) and node.level == 0 and node.module:
                names = [node.module]
            for name in names:
                ok = name == "stereoloc_gym.errors" or name.startswith("stereoloc_gym.optimizers")
                if name.split(".")[0] == "stereoloc_gym" and not ok:
                    bad.append(f"{path.relative_to(REPO)}: import {name}")
    assert not bad, "; ".join(bad)


# --------------------------------------------------------------------------- output paths


def test_output_path_under_a_regular_file(tmp_path: Path) -> None:
    blocker = tmp_path / "plain.txt"
    blocker.write_text("x")
    for kind in ("file", "dir"):
        with pytest.raises(OutputPathError) as err:
            check_output_path(blocker / "sub" / "out.gif", "--gif", kind=kind)  # type: ignore[arg-type]
        msg = str(err.value)
        assert "--gif" in msg and str(blocker / "sub" / "out.gif") in msg
        assert f"{str(blocker)!r} is a file, not a directory" in msg
    assert sorted(p.name for p in tmp_path.iterdir()) == ["plain.txt"]  # nothing created


def test_output_path_kinds(tmp_path: Path) -> None:
    f = tmp_path / "f.json"
    f.write_text("{}")
    with pytest.raises(OutputPathError, match=r"--out .*is an existing file, not a directory"):
        check_output_path(f, "--out", kind="dir")
    with pytest.raises(OutputPathError, match=r"--out .*is an existing directory, not a file"):
        check_output_path(tmp_path, "--out", kind="file")
    with pytest.raises(OutputPathError, match="empty path"):
        check_output_path("", "--out", kind="file")
    assert check_output_path(f, "--out", kind="file") == f  # overwritten in place
    assert check_output_path(tmp_path, "--out", kind="dir") == tmp_path
    new = tmp_path / "a" / "b" / "c.gif"
    assert check_output_path(new, "--gif", kind="file") == new
    assert not (tmp_path / "a").exists()  # checked, not created


@pytest.mark.skipif(os.geteuid() == 0, reason="root may write anywhere")
def test_output_path_without_permission(tmp_path: Path) -> None:
    locked = tmp_path / "locked"
    locked.mkdir()
    locked.chmod(0o500)
    try:
        with pytest.raises(OutputPathError, match=r"--out .*no permission to write in"):
            check_output_path(locked / "calib.json", "--out", kind="file")
        with pytest.raises(OutputPathError, match="no permission to create directories in"):
            check_output_path(locked / "runs" / "quick", "--out", kind="dir")
    finally:
        locked.chmod(0o700)


def test_the_root_imports_nothing_of_the_package() -> None:
    """``optimizers`` may import ``stereoloc_gym.errors``: it must stay dependency-free."""
    tree = ast.parse((REPO / "stereoloc_gym" / "errors.py").read_text(encoding="utf-8"))
    imported = [n.module for n in ast.walk(tree) if isinstance(n, ast.ImportFrom)]
    imported += [a.name for n in ast.walk(tree) if isinstance(n, ast.Import) for a in n.names]
    assert [m for m in imported if m != "__future__"] == []


#: Builtin exceptions the package may raise directly: ``AttributeError`` from a module's
#: ``__getattr__`` (the attribute protocol needs exactly it), ``SystemExit`` of a
#: script's ``__main__`` block (an exit status, not an error).
_PROTOCOL_RAISES = {"AttributeError", "SystemExit"}


def _builtin_raises(path: Path, root: Path = REPO) -> list[str]:
    """``file:line name`` of every ``raise <builtin exception>(...)`` in a source file."""
    import builtins

    found = []
    for node in ast.walk(ast.parse(path.read_text(encoding="utf-8"))):
        if not isinstance(node, ast.Raise) or node.exc is None:
            continue
        exc = node.exc.func if isinstance(node.exc, ast.Call) else node.exc
        name = exc.id if isinstance(exc, ast.Name) else None
        obj = getattr(builtins, name, None) if name else None
        if isinstance(obj, type) and issubclass(obj, BaseException):
            if name not in _PROTOCOL_RAISES:
                found.append(f"{path.relative_to(root)}:{node.lineno} {name}")
    return found


def test_the_package_raises_only_its_own_errors():
    """No module raises a builtin exception directly: every error it raises is a
    StereoLocError (each of ours keeps the builtin base it replaces, so ``except
    ValueError`` still works), which the CLI prints as one line."""
    sources = [p for d in ("stereoloc_gym", "optimizers") for p in (REPO / d).rglob("*.py")]
    found = [hit for p in sorted(sources) for hit in _builtin_raises(p)]
    assert found == [], "raise a StereoLocError subclass instead: " + ", ".join(found)


def test_the_builtin_raise_check_can_fail(tmp_path):
    bad = tmp_path / "probe.py"
    bad.write_text("def f():\n    raise ValueError('x')\n    raise StereoLocError\n")
    assert _builtin_raises(bad, tmp_path) == ["probe.py:2 ValueError"]
