"""The planner's answer to one request (:class:`RollPlan`): the down-stroke, the model it was planned with, and the
roll it predicts. Made by :class:`rollflap_ros.model.inverse.RollPlanner`; carried in a DownstrokeProfile
(:mod:`rollflap_ros.messages`). A module of its own, so that what only carries or flies a plan (the sim, the
driver) does not load the planner's solvers.
"""
from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from rollflap_ros.base import checks

from .kinematics import wing_motion
from .params import ModelParams


@dataclass(frozen=True)
class RollPlan:
    """The planner's answer to one request.

    Attributes
    ----------
    feasible : bool
        True when the stroke flies the requested roll. False: ``reason`` says why; the stroke fields then hold the
        nearest reachable roll's stroke, or NaN when there is none (an invalid request).
    reason : str
        Empty when feasible.
    profile : str
        Kinematic family of the stroke.
    params : ModelParams
        The model actually used (U scaled to ``stroke_duration``).
    stroke_duration : float
        t_f in s (NaN echoed as given).
    sweep_right, sweep_left : float
        Δφ_r, Δφ_L in rad, >= 0.
    peak_right, peak_left : float
        Peak-speed times as fractions of the stroke.
    requested_roll : float
        ψ_des in rad, as requested.
    predicted_roll : float
        ψ(t_f) the model predicts for the stroke, rad (ψ > 0: right bank).
    predicted_roll_rate : float
        ψ̇(t_f) the model predicts, rad/s (zero momentum: ~0).
    """

    feasible: bool
    reason: str
    profile: str
    params: ModelParams
    stroke_duration: float
    sweep_right: float
    sweep_left: float
    peak_right: float
    peak_left: float
    requested_roll: float
    predicted_roll: float
    predicted_roll_rate: float

    @property
    def has_stroke(self) -> bool:
        """Whether the plan carries a stroke to fly (feasible, or the nearest reachable one)."""
        return math.isfinite(self.sweep_right) and math.isfinite(self.stroke_duration)

    def sample(self, *, rate_hz: float) -> tuple[np.ndarray, ...]:
        """Both wings over the stroke, sampled at ``rate_hz`` or a little faster so that both ends are samples.

        Parameters
        ----------
        rate_hz : float
            Sample rate in Hz, > 0.

        Returns
        -------
        t, q_right, q_left, qd_right, qd_left, qdd_right, qdd_left : numpy.ndarray
            Times [s] from the stroke start (0 … t_f), joint angles [rad] from the start position, rates [rad/s] and
            accelerations [rad/s²], all down-stroke positive.
        """
        if not (isinstance(rate_hz, (int, float)) and math.isfinite(rate_hz) and rate_hz > 0.0):
            checks.fail("rate_hz", "a finite number > 0", rate_hz)
        if not self.has_stroke:
            raise ValueError(f"the plan has no stroke to sample: {self.reason}")
        n = max(2, math.ceil(self.stroke_duration * rate_hz - 1e-9) + 1)
        tau = np.linspace(0.0, 1.0, n)
        right = wing_motion(profile=self.profile, sweep=self.sweep_right, peak=self.peak_right, tau=tau)
        left = wing_motion(profile=self.profile, sweep=self.sweep_left, peak=self.peak_left, tau=tau)
        scale = (1.0, 1.0 / self.stroke_duration, 1.0 / self.stroke_duration**2)
        (q_r, qd_r, qdd_r), (q_l, qd_l, qdd_l) = ([v * k for v, k in zip(w, scale)] for w in (right, left))
        return tau * self.stroke_duration, q_r, q_l, qd_r, qd_l, qdd_r, qdd_l
