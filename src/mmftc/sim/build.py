"""The controller of a run, built for its scenario.

``controller_for(name, scenario, **params)`` is ``make_controller`` on the car the controllers are
designed on and the scenario's Ts, with the settings the scenario implies and the user did not
give:

- the actuation delay (``[actuators] delay_steps``), which every LQR-MPC compensates
  (``MPCConfig.delay_steps``) when it knows it.  A controller given another delay on purpose keeps
  it; the run's metadata then says ``delay_mismatch`` (``loop._delay_meta``);
- on a plant that is not of the model's family (:func:`plant_is_model`: CommonRoad's cars),
  :data:`FOREIGN_PLANT_PARAMS`: ``slip_target_weight`` 0.01 (the reference's slip angles and slip
  ratios are the design car's, and following them on another car costs a steady yaw-rate error)
  and ``disturbance_fault_gate`` 1 (the disturbance estimate keeps learning the plant's mismatch
  while a fault is believed, instead of freezing it in with a fault read from it).
  docs/interop.md ("What the controllers do on it") has the measurements behind both and why
  mmftc's own plant keeps the defaults;
- where the car is not the one the controllers are designed on (another preset in
  ``[controller] vehicle``, or a plant not of the model's family, :func:`model_is_car`),
  :data:`MISMATCH_PARAMS`: ``recognizer_holdoff_s`` 1.5, a commissioning time in which the
  recognizer takes the car healthy while the offset-free tracking learns it (docs/interop.md,
  "Commissioning").
"""

from __future__ import annotations

from mmftc.control.registry import controller_params, make_controller
from mmftc.sim.scenario import Scenario

_DELAY_PARAMS = ("delay_steps", "steer_delay_steps", "motor_delay_steps")
FOREIGN_SLIP_TARGET_WEIGHT = 0.01
"""``slip_target_weight`` of a controller on a plant that is not the model (chosen on
``commonroad-step-20`` and ``campaigns/mismatch.toml``; docs/interop.md)."""
FOREIGN_PLANT_PARAMS = {"slip_target_weight": FOREIGN_SLIP_TARGET_WEIGHT, "disturbance_fault_gate": 1.0}
"""What a controller is built with on a plant not of the model's family (each only where the
controller has it, and not given)."""


MISMATCH_HOLDOFF_S = 1.5
"""``recognizer_holdoff_s`` of a recognising controller on a car that is not its design car (chosen
on ``campaigns/mismatch.toml``; docs/interop.md, "Commissioning")."""
MISMATCH_PARAMS = {"recognizer_holdoff_s": MISMATCH_HOLDOFF_S}
"""What a controller is built with where the car it drives is not the one it is designed on: another
preset (``[controller] vehicle``) or a plant not of the model's family (each only where the
controller has it, and not given)."""


def model_is_car(scenario: Scenario) -> bool:
    """Whether the controllers are designed on the car they drive: the model's family
    (:func:`plant_is_model`) and no other ``[controller] vehicle``."""
    cv = scenario.controller_vehicle
    return plant_is_model(scenario) and (cv is None or cv == scenario.vehicle)


def plant_is_model(scenario: Scenario) -> bool:
    """Whether the plant is of the controllers' model family: mmftc's 8DOF plant, on any preset
    (the same equations; other parameters are what offset-free tracking absorbs: under 0.3 % of
    steady yaw-rate error across the presets), or an FMU, which mmftc cannot see into (the user
    decides).  Not CommonRoad's multi-body cars: another model of other cars."""
    spec = scenario.spec.plant
    return (spec is None or spec.plant_kind != "commonroad-mb")


def scenario_params(name: str, scenario: Scenario) -> dict:
    """The parameters of controller ``name`` that match ``scenario`` (only those it has)."""
    have = {p.name for p in controller_params(name)}
    out: dict = {}
    if not plant_is_model(scenario):
        out.update({k: v for k, v in FOREIGN_PLANT_PARAMS.items() if k in have})
    if not model_is_car(scenario):
        out.update({k: v for k, v in MISMATCH_PARAMS.items() if k in have})
    if not set(_DELAY_PARAMS) <= have:
        return out
    d = scenario.delay_steps
    steer, motor = d[0], d[2]
    if steer == motor:
        return {**out, "delay_steps": steer} if steer else out
    return {**out, "delay_steps": max(steer, motor), "steer_delay_steps": steer, "motor_delay_steps": motor}


def controller_for(name: str, scenario: Scenario, **params):
    """Controller ``name`` for ``scenario``: its design car and Ts, the scenario's settings
    (:func:`scenario_params`) under the ``params`` given; a delay parameter given replaces all
    three of the scenario's."""
    implied = scenario_params(name, scenario)
    if any(k in params for k in _DELAY_PARAMS):
        implied = {k: v for k, v in implied.items() if k not in _DELAY_PARAMS}
    return make_controller(name, scenario.design_vehicle, scenario.Ts, **{**implied, **params})
