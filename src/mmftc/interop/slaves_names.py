"""The variable names of the controller FMUs (``mmftc.interop.slaves``), without pythonfmu."""

from mmftc.params import ACTUATORS, STATE_NAMES, WHEELS

STATE_INPUTS: tuple[str, ...] = tuple(STATE_NAMES)
REF_INPUTS: tuple[str, ...] = ("beta_r", "gamma_r", "alpha_fr", "alpha_rr") + tuple(f"kappa_r_{w}" for w in WHEELS)
SCALAR_INPUTS: tuple[str, ...] = ("v", "v_ref", "delta_driver", "mu", "ax", "ay")
COMMANDS: tuple[str, ...] = tuple(ACTUATORS)
