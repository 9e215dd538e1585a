"""Gymnasium environments (needs ``pip install 'mmftc[gym]'``); importing this registers

- ``mmftc/FaultTolerantVehicle-v0``: one scenario (default ``step-steer-20``);
- ``mmftc/FaultTolerantVehicleFaults-v0``: each episode's scenario and fault drawn from a
  campaign family (``DEFAULT_FAMILY``, or ``family=`` / ``campaign=``).

    import gymnasium as gym
    import mmftc.envs  # noqa: F401
    env = gym.make("mmftc/FaultTolerantVehicle-v0", action_mode="correction")

(or ``gym.make("mmftc.envs:mmftc/FaultTolerantVehicle-v0")`` without the import).  The
spaces and the reward are in ``mmftc.envs.vehicle`` and docs/interop.md.
"""

from __future__ import annotations

import gymnasium as gym

from mmftc.envs.vehicle import DEFAULT_FAMILY, OBS_NAMES, FaultTolerantVehicleEnv

ENV_ID = "mmftc/FaultTolerantVehicle-v0"
FAULTS_ENV_ID = "mmftc/FaultTolerantVehicleFaults-v0"

if ENV_ID not in gym.registry:
    gym.register(id=ENV_ID, entry_point="mmftc.envs.vehicle:FaultTolerantVehicleEnv")
if FAULTS_ENV_ID not in gym.registry:
    gym.register(id=FAULTS_ENV_ID, entry_point="mmftc.envs.vehicle:FaultTolerantVehicleEnv",
                 kwargs={"family": "default"})

__all__ = ["ENV_ID", "FAULTS_ENV_ID", "DEFAULT_FAMILY", "OBS_NAMES", "FaultTolerantVehicleEnv"]
