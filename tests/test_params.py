import math

import pytest

from mmftc.errors import UnknownNameError
from mmftc.params import (ActuatorLimits, MagicFormula, VehicleParams, check_friction, surface,
                          vehicle_preset)


@pytest.mark.parametrize("field,value,allowed", [
    ("m", -1610.0, "> 0"),
    ("m", 0.0, "> 0"),
    ("r", 0.0, "> 0"),
    ("Iz", float("nan"), "finite"),
    ("roll_front_share", 1.0, "(0, 1)"),
    ("h_rc", 0.9, "< h"),
])
def test_vehicle_params_name_the_bad_field(field, value, allowed):
    with pytest.raises(ValueError) as e:
        VehicleParams(**{field: value})
    msg = str(e.value)
    assert f"VehicleParams.{field}" in msg and allowed in msg and repr(value) in msg


@pytest.mark.parametrize("mu", [0.0, -0.2, 1.51, float("inf")])
def test_friction_outside_range_is_rejected(mu):
    with pytest.raises(ValueError, match=r"\(0, 1.5\]"):
        check_friction(mu)
    with pytest.raises(ValueError, match="MagicFormula.D"):
        MagicFormula(B=10, C=1.9, D=mu, E=0.97)


def test_magic_formula_validation():
    with pytest.raises(ValueError, match="MagicFormula.C"):
        MagicFormula(B=10, C=0.9, D=1.0, E=0.97)
    with pytest.raises(ValueError, match="MagicFormula.E"):
        MagicFormula(B=10, C=1.9, D=1.0, E=1.2)
    with pytest.raises(ValueError, match="ActuatorLimits.torque_max"):
        ActuatorLimits(torque_max=-5)


def test_preset_values_and_derived():
    v = vehicle_preset()
    b = v.body
    assert (b.m, b.Iz, b.Ix, b.lf, b.lr, b.track, b.h) == (1610.0, 2059.2, 700.7, 1.05, 1.61, 1.565, 0.65)
    assert math.isclose(sum(b.static_loads()), b.m * 9.81)
    assert math.isclose(v.limits.torque_max, 1000.0)
    # the front carries lr/L of the weight
    assert math.isclose(b.static_loads()[0] * 2, b.m * 9.81 * b.lr / b.L)


def test_surfaces_are_the_mathworks_sets():
    assert (surface("dry").longitudinal.B, surface("dry").longitudinal.C,
            surface("dry").longitudinal.D, surface("dry").longitudinal.E) == (10.0, 1.9, 1.0, 0.97)
    assert surface("wet").mu == 0.82 and surface("snow").mu == 0.3 and surface("ice").mu == 0.1
    with pytest.raises(UnknownNameError, match="did you mean 'snow'"):
        surface("snwo")


def test_peak_slip_solves_the_peak_condition():
    for name in ("dry", "wet", "snow", "ice"):
        mf = surface(name).longitudinal
        bx = mf.B * mf.peak_slip
        arg = bx - mf.E * (bx - math.atan(bx))
        assert math.isclose(mf.C * math.atan(arg), math.pi / 2, rel_tol=1e-12)
