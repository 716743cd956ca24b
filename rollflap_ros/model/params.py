"""Model parameters: the physical set and the dimensionless (C*, I*, U) set the equations use."""

from __future__ import annotations

from dataclasses import dataclass, fields, replace

from rollflap_ros.base import checks

# What the nodes accept for C*, I* and U (their ROS parameters' ranges, and where `rollflap identify` clips the
# parameter file it writes): beyond them the planner's tables and the sim's physics are not checked.
C_STAR_RANGE = (1e-3, 100.0)
I_STAR_RANGE = (0.0, 10.0)
U_STAR_RANGE = (0.0, 50.0)
# Bearing friction per body inertia: b [1/s] and c [rad/s^2] (the sim's ranges, and the identification's bounds).
BEARING_VISCOUS_RANGE = (0.0, 1000.0)
BEARING_COULOMB_RANGE = (0.0, 10000.0)


@dataclass(frozen=True)
class ModelParams:
    """Dimensionless parameters of the roll model (docs/model.md).

    Attributes
    ----------
    c_star : float
        Aerodynamic parameter C* = κ / I_b, κ = ρ C_N0 c̄ s̄⁴ / 8. Must be > 0.
    i_star : float
        Relative wing inertia I* = I_w / I_b (per wing). Must be >= 0.
    u_star : float
        Dimensionless forward speed U = V∞ t_f / s̄. Must be >= 0. It is the only parameter that depends on the
        stroke duration t_f.
    """

    c_star: float
    i_star: float = 0.0
    u_star: float = 0.0

    def __post_init__(self) -> None:
        checks.positive("c_star", self.c_star)
        checks.non_negative("i_star", self.i_star)
        checks.non_negative("u_star", self.u_star)
        for f in fields(self):
            object.__setattr__(self, f.name, float(getattr(self, f.name)))

    def with_stroke_duration(self, *, duration: float, reference_duration: float) -> ModelParams:
        """Return the parameters for a different stroke duration at the same airspeed and wing length.

        Parameters
        ----------
        duration : float
            New stroke duration t_f in s, > 0.
        reference_duration : float
            Stroke duration in s at which ``u_star`` was given, > 0.

        Returns
        -------
        ModelParams
            Same C* and I*; U scaled by ``duration / reference_duration`` (U = V∞ t_f / s̄ is linear in t_f).
        """
        checks.positive("duration", duration)
        checks.positive("reference_duration", reference_duration)
        return replace(self, u_star=self.u_star * duration / reference_duration)


@dataclass(frozen=True)
class PhysicalParams:
    """Physical parameters of the flapping-wing body on the roll rig, SI units.

    Attributes
    ----------
    air_density : float
        ρ in kg/m³, > 0.
    mean_chord : float
        Mean wing chord c̄ in m, > 0.
    wing_length : float
        Wing length s̄ (root to tip, measured from the roll axis) in m, > 0.
    body_inertia : float
        Roll inertia of the body I_b in kg·m², > 0.
    wing_inertia : float
        Roll inertia of one wing about the roll axis I_w in kg·m², >= 0.
    airspeed : float
        Free-stream speed V∞ along the roll axis in m/s, >= 0.
    stroke_duration : float
        Down-stroke duration t_f in s, > 0.
    c_n0 : float
        Normal-force coefficient slope C_N0 of C_N = C_N0 sin α, > 0 (paper: 2.0).
    """

    air_density: float
    mean_chord: float
    wing_length: float
    body_inertia: float
    wing_inertia: float
    airspeed: float
    stroke_duration: float
    c_n0: float = 2.0

    def __post_init__(self) -> None:
        for name in ("air_density", "mean_chord", "wing_length", "body_inertia", "stroke_duration", "c_n0"):
            checks.positive(name, getattr(self, name))
        checks.non_negative("wing_inertia", self.wing_inertia)
        checks.non_negative("airspeed", self.airspeed)
        for f in fields(self):
            object.__setattr__(self, f.name, float(getattr(self, f.name)))

    @property
    def kappa(self) -> float:
        """κ = ρ C_N0 c̄ s̄⁴ / 8 in kg·m² (an inertia)."""
        return self.air_density * self.c_n0 * self.mean_chord * self.wing_length**4 / 8.0

    @classmethod
    def from_model(
        cls,
        *,
        model: ModelParams,
        air_density: float,
        mean_chord: float,
        wing_length: float,
        stroke_duration: float,
        c_n0: float = 2.0,
    ) -> PhysicalParams:
        """Return the physical parameters that realise ``model`` with the given wing geometry and stroke duration.

        Inverts :meth:`to_model`: I_b = κ / C*, I_w = I* I_b, V∞ = U s̄ / t_f (SI units as in the attributes).
        """
        for name, value in (
            ("air_density", air_density),
            ("mean_chord", mean_chord),
            ("wing_length", wing_length),
            ("stroke_duration", stroke_duration),
            ("c_n0", c_n0),
        ):
            checks.positive(name, value)
        kappa = air_density * c_n0 * mean_chord * wing_length**4 / 8.0
        body_inertia = kappa / model.c_star
        return cls(
            air_density=air_density,
            mean_chord=mean_chord,
            wing_length=wing_length,
            body_inertia=body_inertia,
            wing_inertia=model.i_star * body_inertia,
            airspeed=model.u_star * wing_length / stroke_duration,
            stroke_duration=stroke_duration,
            c_n0=c_n0,
        )

    def to_model(self) -> ModelParams:
        """Return the dimensionless parameters C* = κ/I_b, I* = I_w/I_b, U = V∞ t_f / s̄."""
        return ModelParams(
            c_star=self.kappa / self.body_inertia,
            i_star=self.wing_inertia / self.body_inertia,
            u_star=self.airspeed * self.stroke_duration / self.wing_length,
        )
