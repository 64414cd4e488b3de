"""Output paths checked before the work that fills them starts.

A benchmark or an episode can run for hours; an output path that cannot be written
must be refused before the first frame, not after the last one. :func:`check_output_path`
checks a path without creating anything: what exists must be of the right kind and
writable, and what does not exist must be creatable (its nearest existing ancestor is
a writable directory, and no ancestor is a regular file).

Example::

    check_output_path(args.gif, "--gif", kind="file")
    check_output_path(args.out, "--out", kind="dir")
"""

from __future__ import annotations

import os
from pathlib import Path
from typing import Literal

from stereoloc_gym.errors import StereoLocError

__all__ = ["OutputPathError", "check_output_path"]


class OutputPathError(StereoLocError, OSError):
    """An output path cannot be written; the message names the option and the path."""


def _nearest_existing(path: Path) -> Path:
    """``path`` itself or its nearest ancestor that exists (``.`` for a relative path)."""
    p = path
    while not os.path.exists(p) and p.parent != p:
        p = p.parent
    return p


def check_output_path(
    path: str | os.PathLike[str],
    option: str,
    *,
    kind: Literal["file", "dir"],
    replace_in_parent: bool = False,
) -> Path:
    """Refuse an output path that cannot be written, before anything is written.

    Nothing is created; a later writer still makes the missing directories.

    Args:
        path: the path the command will write.
        option: what named it, for the message (``"--out"``, ``"--gif"``, ``"--leaderboard"``).
        kind: ``"file"`` (a file written in place) or ``"dir"`` (a directory written into).
        replace_in_parent: the writer builds the output beside it and renames it into
            place (e.g. a native log), so the parent directory must be writable too.

    Returns:
        ``path`` as a :class:`~pathlib.Path`.

    Raises:
        OutputPathError: naming ``option`` and ``path``: an existing directory where a
            file is written or an existing file where a directory is, an ancestor that
            is a regular file, or a directory without write permission (an ``OSError``).
    """
    if not os.fspath(path):
        raise OutputPathError(f"{option}: empty path")
    p = Path(path)
    where = f"{option} {str(p)!r}"
    if os.path.exists(p):
        if kind == "dir" and not p.is_dir():
            raise OutputPathError(f"{where}: is an existing file, not a directory")
        if kind == "file" and p.is_dir():
            raise OutputPathError(f"{where}: is an existing directory, not a file")
        mode = os.W_OK | (os.X_OK if kind == "dir" else 0)
        if not os.access(p, mode):
            raise OutputPathError(f"{where}: no permission to write it")
        if not replace_in_parent:
            return p
    parent = p.parent
    base = _nearest_existing(parent)
    if not base.is_dir():
        raise OutputPathError(f"{where}: {str(base)!r} is a file, not a directory")
    if not os.access(base, os.W_OK | os.X_OK):
        action = "write in" if base == parent else "create directories in"
        raise OutputPathError(f"{where}: no permission to {action} {str(base)!r}")
    return p
