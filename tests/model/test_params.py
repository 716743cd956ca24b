"""Parameter validation and the physical → dimensionless conversion of docs/model.md."""

import math

import pytest

from rollflap_ros.model.params import ModelParams, PhysicalParams

PHYS = dict(air_density=1.2, mean_chord=0.1, wing_length=0.5, body_inertia=0.02, wing_inertia=0.004,
            airspeed=3.0, stroke_duration=0.2)


@pytest.mark.parametrize(
    "field, value",
    [("c_star", 0.0), ("c_star", -1.0), ("c_star", math.inf), ("c_star", math.nan),
     ("i_star", -0.1), ("i_star", math.inf), ("u_star", -1e-9), ("u_star", math.nan)],
)
def test_model_params_reject_bad_values_naming_the_field(field, value):
    kwargs = {"c_star": 1.0, field: value}
    with pytest.raises(ValueError, match=field):
        ModelParams(**kwargs)


@pytest.mark.parametrize(
    "field, value",
    [("air_density", 0.0), ("mean_chord", -0.1), ("wing_length", math.inf), ("body_inertia", 0.0),
     ("wing_inertia", -1.0), ("airspeed", -1.0), ("stroke_duration", 0.0), ("c_n0", math.nan)],
)
def test_physical_params_reject_bad_values_naming_the_field(field, value):
    with pytest.raises(ValueError, match=field):
        PhysicalParams(**{**PHYS, field: value})


def test_to_model_matches_the_definitions_by_hand():
    m = PhysicalParams(**PHYS).to_model()
    kappa = 1.2 * 2.0 * 0.1 * 0.5**4 / 8.0
    assert m.c_star == pytest.approx(kappa / 0.02, rel=1e-14)
    assert m.i_star == pytest.approx(0.2, rel=1e-14)
    assert m.u_star == pytest.approx(3.0 * 0.2 / 0.5, rel=1e-14)


def test_from_model_inverts_to_model():
    phys = PhysicalParams(**PHYS)
    back = PhysicalParams.from_model(model=phys.to_model(), air_density=1.2, mean_chord=0.1, wing_length=0.5,
                                     stroke_duration=0.2)
    for name in PHYS:
        assert getattr(back, name) == pytest.approx(PHYS[name], rel=1e-12)
    with pytest.raises(ValueError, match="mean_chord"):
        PhysicalParams.from_model(model=phys.to_model(), air_density=1.2, mean_chord=-1, wing_length=0.5,
                                  stroke_duration=0.2)


def test_with_stroke_duration_agrees_with_recomputing_from_physics():
    phys = PhysicalParams(**PHYS)
    longer = PhysicalParams(**{**PHYS, "stroke_duration": 0.35}).to_model()
    scaled = phys.to_model().with_stroke_duration(duration=0.35, reference_duration=0.2)
    assert scaled.u_star == pytest.approx(longer.u_star, rel=1e-14)
    assert (scaled.c_star, scaled.i_star) == (longer.c_star, longer.i_star)
    with pytest.raises(ValueError, match="reference_duration"):
        phys.to_model().with_stroke_duration(duration=0.3, reference_duration=0.0)
