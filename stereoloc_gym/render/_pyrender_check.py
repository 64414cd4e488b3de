"""Refuse a Python environment where both ``pyrender`` and ``pyrender2`` are installed.

The two distributions install the same ``pyrender/`` package directory, so whichever
was installed last has silently overwritten the files of the other (and uninstalling
either removes files the other needs). The code is then a mix nobody tested, and the
renderer patches private details of ``pyrender2`` 0.2. pip records each installed
distribution in its own ``*.dist-info`` folder, so both are visible to
:mod:`importlib.metadata` even though only one ``pyrender/`` survives.

Importing this module runs the check; :mod:`stereoloc_gym.render` imports it first, before
anything imports ``pyrender``: the renderer is the only code that imports it, so a
user who only reads results or builds a leaderboard is not stopped by it.
"""

from __future__ import annotations

import sys
from collections.abc import Sequence
from importlib import metadata

from stereoloc_gym.errors import StereoLocError

#: The distributions that install the ``pyrender`` package directory.
PYRENDER_DISTRIBUTIONS = ("pyrender", "pyrender2")

_FIX = "pip uninstall -y pyrender pyrender2 && pip install 'pyrender2>=0.2,<0.3'"


class PyrenderConflictError(StereoLocError, ImportError):
    """``pyrender`` and ``pyrender2`` are both installed; the message names their
    versions and locations and the pip command that repairs the environment."""


def installed_pyrender_distributions(
    path: Sequence[str] | None = None,
) -> dict[str, tuple[str, str]]:
    """The installed distributions that provide the ``pyrender`` package.

    Args:
        path: Folders to search, first match of a name wins (as for imports);
            ``sys.path`` when None.

    Returns:
        ``{name: (version, location)}`` for each of ``pyrender`` and ``pyrender2``
        found; ``location`` is the folder holding its ``*.dist-info``.
    """
    search = list(sys.path if path is None else path)
    found: dict[str, tuple[str, str]] = {}
    for name in PYRENDER_DISTRIBUTIONS:
        for dist in metadata.distributions(name=name, path=search):
            location = str(dist.locate_file(""))
            found[name] = (dist.version, location)
            break
    return found


def check_pyrender_distributions(path: Sequence[str] | None = None) -> None:
    """Raise if ``pyrender`` and ``pyrender2`` are both installed.

    Args:
        path: Folders to search; ``sys.path`` when None.

    Raises:
        PyrenderConflictError: both distributions are installed (on ``path``).
    """
    found = installed_pyrender_distributions(path)
    if len(found) < len(PYRENDER_DISTRIBUTIONS):
        return
    seen = "; ".join(f"{name} {ver} in {loc}" for name, (ver, loc) in sorted(found.items()))
    raise PyrenderConflictError(
        f"both pyrender and pyrender2 are installed ({seen}): they install the same "
        "'pyrender' package directory, so one has overwritten the other's files. "
        f"stereoloc-gym needs pyrender2 alone: {_FIX}"
    )


check_pyrender_distributions()
