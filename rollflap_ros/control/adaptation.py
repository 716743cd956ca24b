"""The controller's C*, I* estimates, corrected after every cycle from what the rig measured.

This is the identification of :mod:`rollflap_ros.model.identify` run on the fly: after each cycle the recorded
samples of the last ``max_cycles`` cycles are fitted again by output error, starting from the current estimates
(U is held at its value). While the data cannot determine C* and I* (one cycle of a symmetric stroke, say), the
estimates stay as they are and :attr:`OnlineIdentification.note` says why. The body is never re-centred between
cycles: each window's start roll is a free offset and its start rate the measured one.

A cycle the rig did not fly as its samples say (a servo stream that stalled and caught up between two telemetry
frames, a body knocked by hand) fits the model worse than the others: from ``min_judged`` cycles on, a cycle whose
residual RMS is more than ``outlier_ratio`` times the median of the others (and more than ``MIN_OUTLIER_RMS``) is
left out and the rest fitted again,
one cycle per update (:attr:`OnlineIdentification.rejected` counts them). The fit absorbs a wrong start model,
since every cycle is fitted with the same C*, I*; only a cycle that no C*, I* explains stands out.
"""
from __future__ import annotations

from collections import deque

import numpy as np

from rollflap_ros.base import checks
from rollflap_ros.model.identify import IdentificationError, RigRecording, identify
from rollflap_ros.model.params import ModelParams

# Cycles kept for the fit: enough to separate C* from I*, few enough that a fit stays well under a second.
MAX_CYCLES = 6
# A cycle is left out when its residual RMS exceeds this many times the median of the others' (judged from this many
# cycles on: with two, neither can be told to be the odd one). On the emulated rig the cycles flown as planned fit
# within 1.5x of each other (encoder noise dominates); a cycle flown 20 % faster than its samples say, about 10x.
OUTLIER_RATIO = 4.0
MIN_JUDGED = 3
# rad: a cycle that fits within this is explained, however much better the others fit. The fit's own systematic
# residual (its wing-rate estimate at the kinks) grows with the stroke: on noise-free 500 Hz samples of the paper's
# equation a 45 deg cycle leaves 6e-4 rad, 10x the smaller cycles'. The bent cycles of the HIL test left 6e-3-2e-2.
MIN_OUTLIER_RMS = 1e-3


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
    outlier_ratio : float or None
        A cycle whose residual RMS exceeds this many times the median of the others' is left out (None: none is).
    min_judged : int
        Cycles needed before one is judged an outlier (>= 3).

    Attributes
    ----------
    estimates : ModelParams
        The current estimates.
    note : str
        What the last update did, for a log or /diagnostics.
    rejected : int
        Cycles left out as outliers so far.
    """

    def __init__(self, *, c_star: float, i_star: float, u_star: float, stroke_duration: float,
                 max_cycles: int = MAX_CYCLES, outlier_ratio: float | None = OUTLIER_RATIO,
                 min_judged: int = MIN_JUDGED) -> None:
        self.estimates = ModelParams(c_star=c_star, i_star=i_star, u_star=u_star)
        checks.positive("stroke_duration", stroke_duration, unit="s")
        checks.integer("max_cycles", max_cycles, minimum=1)
        if outlier_ratio is not None:
            checks.positive("outlier_ratio", outlier_ratio, unit="")
        checks.integer("min_judged", min_judged, minimum=3)
        self._duration = float(stroke_duration)
        self._cycles: deque[RigRecording] = deque(maxlen=max_cycles)
        self._outlier_ratio, self._min_judged = outlier_ratio, min_judged
        self.note = "no cycle flown yet"
        self.rejected = 0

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
        left_out = ""
        try:
            fit = self._fit()
            outlier = self._outlier(fit)
            if outlier is not None:
                index, rms, others = outlier
                del self._cycles[index]
                self.rejected += 1
                left_out = (f"; cycle {index + 1} of {len(self._cycles) + 1} left out (residual {rms:.2g} rad, "
                            f"{rms / others:.3g}x the others' median)")
                fit = self._fit()
        except IdentificationError as error:
            self.note = f"estimates kept: {error}{left_out}"
            return self.estimates
        self.estimates = ModelParams(c_star=fit.c_star, i_star=fit.i_star, u_star=self.estimates.u_star)
        self.note = (f"fitted to {fit.n_strokes} strokes of {len(self._cycles)} cycles: C* {fit.c_star:.4g} "
                     f"± {fit.c_star_se:.2g}, I* {fit.i_star:.4g} ± {fit.i_star_se:.2g}{left_out}")
        return self.estimates

    def _fit(self):
        start = (self.estimates.c_star, max(self.estimates.i_star, 1e-3))
        return identify(recordings=list(self._cycles), u_star=self.estimates.u_star,
                        reference_duration=self._duration, initial=start)

    def _outlier(self, fit) -> tuple[int, float, float] | None:
        """(index, residual RMS [rad], the others' median [rad]) of the cycle that fits worst, if it is an outlier."""
        if self._outlier_ratio is None or len(self._cycles) < self._min_judged:
            return None
        rms = np.full(len(self._cycles), np.nan)
        for window, window_rms in zip(fit.strokes, fit.stroke_rms):
            if not window.coast:
                rms[window.recording] = np.fmax(rms[window.recording], window_rms)
        judged = np.flatnonzero(np.isfinite(rms))
        if judged.size < self._min_judged:
            return None
        worst = int(judged[np.argmax(rms[judged])])
        others = float(np.median(rms[judged[judged != worst]]))
        if rms[worst] > max(self._outlier_ratio * others, MIN_OUTLIER_RMS):
            return worst, float(rms[worst]), others
        return None
