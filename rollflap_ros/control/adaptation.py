"""The controller's C*, I* estimates, corrected after every cycle from what the rig measured.

This is the identification of :mod:`rollflap_ros.model.identify` run on the fly: after each cycle the recorded
samples of the last ``max_cycles`` cycles are fitted again by output error, starting from the current estimates
(U is held at its value). While the data cannot determine C* and I* (one cycle of a symmetric stroke, say), the
estimates stay as they are and :attr:`OnlineIdentification.note` says why. The body is never re-centred between
cycles: each window's start roll is a free offset and its start rate the measured one.
"""
from __future__ import annotations

from collections import deque

import numpy as np

from rollflap_ros.model import checks
from rollflap_ros.model.identify import IdentificationError, RigRecording, identify
from rollflap_ros.model.params import ModelParams

# Cycles kept for the fit: enough to separate C* from I*, few enough that a fit stays well under a second.
MAX_CYCLES = 6


class OnlineIdentification:
    """C*, I* estimates updated cycle by cycle.

    Parameters
    ----------
    c_star, i_star, u_star : float
        Start estimates (C* > 0, I* >= 0, U >= 0 at ``stroke_duration``; U is never fitted).
    stroke_duration : float
        t_f [s] that U refers to.
    max_cycles : int
        Most recent cycles the fit uses.
    """

    def __init__(self, *, c_star: float, i_star: float, u_star: float, stroke_duration: float,
                 max_cycles: int = MAX_CYCLES) -> None:
        self.estimates = ModelParams(c_star=c_star, i_star=i_star, u_star=u_star)
        checks.positive("stroke_duration", stroke_duration, unit="s")
        if not (isinstance(max_cycles, int) and max_cycles >= 1):
            raise ValueError(f"max_cycles must be an integer >= 1, got {max_cycles!r}")
        self._duration = float(stroke_duration)
        self._cycles: deque[RigRecording] = deque(maxlen=max_cycles)
        self.note = "no cycle flown yet"

    def add(self, *, t: np.ndarray, roll: np.ndarray, wing_right: np.ndarray, wing_left: np.ndarray,
            roll_rate: np.ndarray | None = None) -> None:
        """The measured samples of one flown cycle: times [s], roll [rad], wing angles [rad], roll rate [rad/s]
        (None or NaN where the rig measures none); a little rest before and after the wings move."""
        self._cycles.append(RigRecording.from_arrays(t=t, roll=roll, wing_right=wing_right, wing_left=wing_left,
                                                     roll_rate=roll_rate))

    def update(self) -> ModelParams:
        """Fit C*, I* to the cycles added so far; return the estimates (unchanged when the data cannot tell)."""
        if not self._cycles:
            return self.estimates
        start = (self.estimates.c_star, max(self.estimates.i_star, 1e-3))
        try:
            fit = identify(recordings=list(self._cycles), u_star=self.estimates.u_star,
                           reference_duration=self._duration, initial=start)
        except IdentificationError as error:
            self.note = f"estimates kept: {error}"
            return self.estimates
        self.estimates = ModelParams(c_star=fit.c_star, i_star=fit.i_star, u_star=self.estimates.u_star)
        self.note = (f"fitted to {fit.n_strokes} strokes of {len(self._cycles)} cycles: C* {fit.c_star:.4g} "
                     f"± {fit.c_star_se:.2g}, I* {fit.i_star:.4g} ± {fit.i_star_se:.2g}")
        return self.estimates
