"""Controllers: the common interface, the registry, and the baselines."""

from mmftc.control.base import (Command, Controller, Observation, controller_names,
                                controller_summaries, make_controller, register_controller)
from mmftc.control.baselines import PassiveController
from mmftc.vehicle.reference import speed_hold_torques

__all__ = ["Command", "Controller", "Observation", "controller_names", "controller_summaries",
           "make_controller", "register_controller", "PassiveController", "speed_hold_torques"]
