"""The seed paper's bootstrap protocol, frame by frame: which frames bootstrap, track or
re-initialise (see :mod:`stereoloc_gym.tracking.tracker` for the whole loop).
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Literal

from stereoloc_gym.errors import InvalidValueError, StereoLocError

Mode = Literal["bootstrap", "track", "reinit"]


MODES: tuple[Mode, ...] = ("bootstrap", "track", "reinit")


class BootstrapError(StereoLocError, RuntimeError):
    """The tracker cannot bootstrap: no GNSS-INS reading at the episode's first frame."""


@dataclass(frozen=True)
class PolicyDecision:
    """What :class:`BootstrapPolicy` decides for one frame.

    Attributes:
        mode: ``"bootstrap"`` (first run), ``"reinit"`` (a later run) or ``"track"``.
        new_run: this frame starts a bootstrap run (the Kalman filter starts afresh).
        initialize: a tracked frame on which the tracker is (re)initialised from the
            Kalman state of the previous frame.
    """

    mode: Mode
    new_run: bool = False
    initialize: bool = False


class BootstrapPolicy:
    """Frame-by-frame bootstrap / track / reinit decisions (see the module docstring).

    Args:
        bootstrap_frames: ``b >= 1``.
        reinit_on_gnss_return: start a reinit run when GNSS returns after an outage.
    """

    def __init__(self, bootstrap_frames: int, reinit_on_gnss_return: bool = True) -> None:
        if int(bootstrap_frames) < 1:
            raise InvalidValueError(f"bootstrap_frames must be >= 1, got {bootstrap_frames!r}")
        self.bootstrap_frames = int(bootstrap_frames)
        self.reinit_on_gnss_return = bool(reinit_on_gnss_return)
        self._started = False
        self._runs = 0  # bootstrap runs started
        self._in_run = 0  # frames done in the current run (0: not in a run)
        self._pending = False  # a run ended; the next tracked frame initialises
        self._prev_valid = False

    def decide(self, frame: int, gnss_valid: bool) -> PolicyDecision:
        """Decide the mode of ``frame`` (frames must come in order, once each).

        Raises:
            BootstrapError: GNSS invalid at the first frame.
        """
        if not self._started and not gnss_valid:
            raise BootstrapError(
                f"frame {frame}: no valid GNSS-INS reading at the start of the episode; the "
                f"tracker bootstraps from {self.bootstrap_frames} GNSS frames (tracker."
                "bootstrap_frames). Use an outage script that leaves GNSS at the start."
            )
        returned = gnss_valid and not self._prev_valid and self.reinit_on_gnss_return
        continuing = 0 < self._in_run < self.bootstrap_frames
        self._prev_valid = bool(gnss_valid)
        if gnss_valid and (not self._started or continuing or returned):
            new_run = not continuing
            if new_run:
                self._runs += 1
            self._started = True
            self._in_run = 1 if new_run else self._in_run + 1
            self._pending = True
            return PolicyDecision("bootstrap" if self._runs == 1 else "reinit", new_run=new_run)
        self._in_run = 0
        init, self._pending = self._pending, False
        return PolicyDecision("track", initialize=init)
