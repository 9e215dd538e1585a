"""Controllers: the common interface, the registry, the bank controllers and the baselines."""

from mmftc.control.base import Command, Controller, Observation, StatefulController, Status
from mmftc.control.registry import (Param, controller_names, controller_params, controller_summaries,
                                    make_controller, register_controller)

__all__ = ["Command", "Controller", "Observation", "StatefulController", "Status", "Param", "controller_names",
           "controller_params", "controller_summaries", "make_controller", "register_controller"]
