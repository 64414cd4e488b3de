"""The one error root of stereoloc-gym, and the few errors every stage shares.

Every exception class the package defines (``stereoloc_gym`` and the optimizers
installed as ``stereoloc_gym.optimizers``) derives from :class:`StereoLocError`, with the
builtin it has always been as a second base, so both of these work::

    try:
        env = gymnasium.make("stereoloc_gym:StereoLoc-v0", scenario="my.toml")
    except StereoLocError as exc:  # anything stereoloc-gym refuses, one message
        ...
    except ValueError:  # still catches ScenarioError, CostError, ...
        ...

Errors that come from outside the package (a third-party optimizer, nevergrad,
trimesh, the file system) are re-raised as one of ours at the boundary where they
reach it, with the original as ``__cause__``. The ``stereoloc`` command line prints a
:class:`StereoLocError` as one line, ``stereoloc: error: <message>``, and exits with
code 2; anything else is a bug and keeps its traceback.

This module imports nothing of the package, so every stage (``optimizers`` included)
may import it.
"""

from __future__ import annotations

__all__ = [
    "ExistingOutputError",
    "FrameIndexError",
    "InvalidTypeError",
    "InvalidValueError",
    "MissingDependencyError",
    "MissingFileError",
    "ServiceUnavailableError",
    "StateError",
    "StereoLocError",
]


class StereoLocError(Exception):
    """Root of every error stereoloc-gym raises on purpose.

    The message says what is wrong and where: the file, field, frame or optimizer.
    """


class MissingDependencyError(StereoLocError, ImportError):
    """An optional dependency is not installed; the message names the pip command."""


class MissingFileError(StereoLocError, FileNotFoundError):
    """A file the package was asked to read does not exist; the message names it."""


class ExistingOutputError(StereoLocError, FileExistsError):
    """An output the package was asked to write exists and may not be replaced; the
    message names it and how to allow replacing it."""


class InvalidValueError(StereoLocError, ValueError):
    """A value handed to the package is outside its domain (a shape, a range, a name, a
    non-finite number); the message names the argument, key or frame and the value."""


class InvalidTypeError(StereoLocError, TypeError):
    """An argument of the wrong type; the message names it and the type it got."""


class StateError(StereoLocError, RuntimeError):
    """A method was called when its object cannot serve it (before ``reset()``, after
    ``close()`` or the episode's end); the message says which."""


class ServiceUnavailableError(StereoLocError, LookupError):
    """A tracker asked for a service the scenario cannot give (images on a depth-only
    log, a laser on a log without one, a mapping drive of a recording); the message
    names the service, the tracker and the scenario."""


class FrameIndexError(StereoLocError, IndexError):
    """A frame index outside an episode or a recording; the message gives the range."""
