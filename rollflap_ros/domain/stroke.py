"""One planned down-stroke of both wings in physical time: what the sim, the driver and the emulator fly.

Build a :class:`Stroke` from a plan (it refuses any field out of its range, naming the field) and ask it for both
wings' angles and rates at any times with :meth:`Stroke.wings`. Its ranges, ``STROKE_DURATION_RANGE`` and
``MAX_SWEEP``, are the planner's too and live with the kinematics (:mod:`rollflap_ros.model.kinematics`).
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from rollflap_ros.model import checks
from rollflap_ros.model.kinematics import MAX_SWEEP, STROKE_DURATION_RANGE, validate_profile, wing_motion


@dataclass(frozen=True)
class Stroke:
    """An asymmetric down-stroke of both wings, started at t = 0 from the wings' start position.

    Attributes
    ----------
    profile : str
        Kinematics family ("triangular" or "smooth").
    sweep_right, sweep_left : float
        Sweeps Δφ in rad, in [0, MAX_SWEEP] (down-stroke positive).
    peak_right, peak_left : float
        Peak-speed times as fractions of the stroke, in [0, 1].
    duration : float
        Stroke duration t_f in s, within STROKE_DURATION_RANGE.

    Raises
    ------
    ValueError
        A field is out of its range (the message names the field, its range and the value).
    """

    profile: str
    sweep_right: float
    sweep_left: float
    peak_right: float
    peak_left: float
    duration: float

    def __post_init__(self) -> None:
        validate_profile(self.profile)
        for name in ("sweep_right", "sweep_left"):
            checks.within(name, getattr(self, name), 0.0, MAX_SWEEP, unit="rad")
        for name in ("peak_right", "peak_left"):
            checks.fraction(name, getattr(self, name))
        checks.within("stroke duration", self.duration, *STROKE_DURATION_RANGE, unit="s")
        object.__setattr__(self, "_sweeps", np.array([self.sweep_right, self.sweep_left]))
        object.__setattr__(self, "_peaks", np.array([self.peak_right, self.peak_left]))

    @property
    def kinks(self) -> tuple[float, ...]:
        """Times [s] inside the stroke where a wing's acceleration jumps (its peak-speed times), sorted.

        A fixed-step integrator that steps across one of these loses its order;
        :class:`rollflap_ros.sim.flight.RigFlight` steps onto them.
        """
        times = {p * self.duration for p in (self.peak_right, self.peak_left) if 0.0 < p < 1.0}
        return tuple(sorted(times))

    def wings(self, *, t: np.ndarray | float) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
        """Both wings' joint angles [rad] and rates [rad/s] at times ``t`` [s] from the stroke start.

        Times outside [0, duration] are held at the nearest end (the wings rest there).

        Returns
        -------
        q_right, q_left, rate_right, rate_left : numpy.ndarray
            Down-stroke positive joint angles from the start position and their rates.
        """
        tau = np.clip(np.asarray(t, dtype=float) / self.duration, 0.0, 1.0)
        # Both wings in one broadcast call: the per-call overhead dominates for the few times a tick asks for.
        angle, rate, _ = wing_motion(profile=self.profile, sweep=self._sweeps.reshape((2,) + (1,) * tau.ndim),
                                     peak=self._peaks.reshape((2,) + (1,) * tau.ndim), tau=tau)
        return angle[0], angle[1], rate[0] / self.duration, rate[1] / self.duration
