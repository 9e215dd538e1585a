"""The commissioning time (``recognizer_holdoff_s``): implied where the car is not the controllers'
design car, not on mmftc's own car (docs/interop.md, "Commissioning")."""

from __future__ import annotations

import numpy as np
import pytest

import mmftc
from mmftc.sim.build import MISMATCH_HOLDOFF_S, controller_for, model_is_car, scenario_params
from mmftc.sim.loop import simulate
from mmftc.sim.metrics import false_detection_share
from mmftc.sim.scenario import load_scenario, read_toml, shipped_dir


def _step_on(preset: str, controller_vehicle: str | None):
    d = dict(read_toml(shipped_dir() / "step-steer-20.toml"))
    d["vehicle"] = {"preset": preset}
    if controller_vehicle is not None:
        d["controller"] = {"vehicle": controller_vehicle}
    return mmftc.scenario_from_dict(d)


def test_the_holdoff_is_implied_on_another_car_only():
    own = load_scenario("step-steer-20")
    other = _step_on("ddev-compact", "ddev-midsize")
    same = _step_on("ddev-midsize", "ddev-midsize")
    assert model_is_car(own) and model_is_car(same) and not model_is_car(other)
    assert "recognizer_holdoff_s" not in scenario_params("mmftcs", own)
    assert "recognizer_holdoff_s" not in scenario_params("mmftcs", same)
    assert scenario_params("mmftcs", other)["recognizer_holdoff_s"] == MISMATCH_HOLDOFF_S
    assert "recognizer_holdoff_s" not in scenario_params("mpc", other)        # only where it exists
    assert controller_for("mmftcs", other).holdoff_s == MISMATCH_HOLDOFF_S
    assert controller_for("mmftcs", other, recognizer_holdoff_s=0.0).holdoff_s == 0.0   # given wins


def test_the_residuals_weigh_nothing_during_the_holdoff():
    from mmftc.control.base import Observation
    c = controller_for("mmftcs", load_scenario("step-steer-20"), recognizer_holdoff_s=1.5)
    st = c.initial_state()
    obs = lambda t: Observation(k=int(t / 0.05), t=t, x=np.zeros(8), ref=np.zeros(8), v=20.0, v_ref=20.0,  # noqa: E731
                                delta_driver=0.0, mu=1.0, u_prev=np.zeros(6))
    assert c.trust(st, obs(1.45)) == 0.0 and c.trust(st, obs(1.5)) == 1.0


def test_with_the_holdoff_another_cars_mismatch_is_not_read_as_faults():
    """The compact car driven by controllers designed on the midsize car, fault-free: without the
    holdoff the recognizer reads the mismatch as a fault in most samples; with it (implied), in
    none after it learned the car."""
    sc = _step_on("ddev-compact", "ddev-midsize")
    with_it = false_detection_share(simulate(sc, controller_for("mmftcs", sc)))
    without = false_detection_share(simulate(sc, controller_for("mmftcs", sc, recognizer_holdoff_s=0.0)))
    assert without >= 0.5 and with_it <= 0.05, (without, with_it)


@pytest.mark.parametrize("bad", [-1.0, 61.0])
def test_a_holdoff_out_of_range_is_refused(bad):
    from mmftc.errors import UserInputError
    with pytest.raises(UserInputError, match="recognizer_holdoff_s"):
        controller_for("mmftcs", load_scenario("step-steer-20"), recognizer_holdoff_s=bad)


def test_the_fuzzy_features_keep_their_memory_for_a_sample_of_no_trust():
    from mmftc.recognizer.features import ResidualFeatures
    f = ResidualFeatures()
    s0 = f.initial_state()
    r, u = np.r_[0.01, 0, 50, 0, 0, 0], np.r_[0.02, 0, 100, 100, 100, 100]
    _, kept = f.update(s0, r, u, 0.0)
    assert kept == s0
    a, sa = f.update(s0, r, u)
    b, sb = f.update(s0, r, u, 1.0)
    np.testing.assert_array_equal(a, b)
    assert sa == sb
