"""The controller of a run, built for its scenario.

``controller_for(name, scenario, **params)`` is ``make_controller`` on the car the controllers are
designed on and the scenario's Ts, with the settings the scenario implies and the user did not
give: today the actuation delay (``[actuators] delay_steps``), which every LQR-MPC compensates
(``MPCConfig.delay_steps``) when it knows it.  A controller given another delay on purpose keeps
it; the run's metadata then says ``delay_mismatch`` (``loop._delay_meta``).
"""

from __future__ import annotations

from mmftc.control.registry import controller_params, make_controller
from mmftc.sim.scenario import Scenario

_DELAY_PARAMS = ("delay_steps", "steer_delay_steps", "motor_delay_steps")


def scenario_params(name: str, scenario: Scenario) -> dict:
    """The parameters of controller ``name`` that match ``scenario`` (only those it has)."""
    have = {p.name for p in controller_params(name)}
    if not set(_DELAY_PARAMS) <= have:
        return {}
    d = scenario.delay_steps
    steer, motor = d[0], d[2]
    if steer == motor:
        return {"delay_steps": steer} if steer else {}
    return {"delay_steps": max(steer, motor), "steer_delay_steps": steer, "motor_delay_steps": motor}


def controller_for(name: str, scenario: Scenario, **params):
    """Controller ``name`` for ``scenario``: its design car and Ts, the scenario's settings
    (:func:`scenario_params`) under the ``params`` given; a delay parameter given replaces all
    three of the scenario's."""
    implied = scenario_params(name, scenario)
    if any(k in params for k in _DELAY_PARAMS):
        implied = {}
    return make_controller(name, scenario.design_vehicle, scenario.Ts, **{**implied, **params})
