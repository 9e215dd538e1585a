"""mmftc: multiple-model fault-tolerant control of distributed-drive electric vehicles.

An implementation of the MMFTCS of Liu, Shi, Yuan and Li (J. Braz. Soc. Mech. Sci.
Eng. 41:531, 2019) and a workbench around it.  The small public API:

>>> import mmftc
>>> scenario = mmftc.load_scenario("step-steer-20")
>>> controller = mmftc.make_controller("passive", scenario.vehicle, scenario.Ts)
>>> traj = mmftc.simulate(scenario, controller)
>>> metrics = mmftc.compute_metrics(traj)
"""

from mmftc._jit import set_compiled, use_compiled  # noqa: E402
from mmftc._version import __version__  # noqa: E402

from mmftc.control.base import Command, Controller, Observation, Status  # noqa: E402
from mmftc.control.registry import (Param, controller_names, controller_params,  # noqa: E402
                                    make_controller, register_controller)
from mmftc.faults import (TYPICAL_MODES, ActuatorFault, FaultEvent, FaultPlan,  # noqa: E402
                          FaultSchedule, ModeSchedule, loss_of_effectiveness, offset, stuck)
from mmftc.params import (ActuatorLimits, MagicFormula, StabilityLimits, TyreParams,  # noqa: E402
                          Vehicle, VehicleParams, surface, vehicle_preset)
from mmftc.sim.loop import LoopConfig, simulate  # noqa: E402
from mmftc.sim.metrics import compute_metrics  # noqa: E402
from mmftc.sim.scenario import Scenario, load_scenario, parse_scenario, shipped_scenarios  # noqa: E402

scenario_from_dict = parse_scenario
"""A scenario from a dict with the fields of a scenario file (``mmftc.sim.scenario.parse_scenario``):
``mmftc.scenario_from_dict({"name": "mine", "steps": 100, "steer": {"kind": "step", "angle_deg":
1.0}})``; a mistake is a UserInputError naming the field (docs/scenarios.md)."""
from mmftc.sim.trajectory import Trajectory  # noqa: E402
from mmftc.vehicle.model import ModelParams  # noqa: E402
from mmftc.vehicle.plant import Plant, PlantConfig  # noqa: E402
from mmftc.vehicle.protocol import PlantProtocol  # noqa: E402
from mmftc.vehicle.reference import ReferenceConfig, reference  # noqa: E402

__all__ = [
    "__version__", "set_compiled", "use_compiled", "Command", "Controller", "Observation", "Status", "Param",
    "controller_names", "controller_params", "make_controller",
    "register_controller", "TYPICAL_MODES", "ActuatorFault", "FaultEvent", "FaultPlan",
    "FaultSchedule", "ModeSchedule", "loss_of_effectiveness", "offset", "stuck", "ActuatorLimits",
    "MagicFormula", "StabilityLimits", "TyreParams", "Vehicle", "VehicleParams", "surface",
    "vehicle_preset", "LoopConfig", "simulate", "compute_metrics", "Scenario", "load_scenario", "scenario_from_dict",
    "shipped_scenarios", "Trajectory", "ModelParams", "Plant", "PlantConfig", "PlantProtocol", "ReferenceConfig",
    "reference",
]
