"""Gymnasium environments (needs ``pip install 'mmftc[gym]'``); importing this registers

- ``mmftc/FaultTolerantVehicle-v0``: one scenario (default ``step-steer-20``, 120 steps);
- ``mmftc/FaultTolerantVehicleFaults-v0``: each episode's scenario and fault drawn from a
  campaign family (``DEFAULT_FAMILY``, or ``family=`` / ``campaign=``; 80 steps),

each with ``max_episode_steps`` its default episode's steps and the render mode
``"rgb_array"``::

    import gymnasium as gym
    import mmftc.envs  # noqa: F401
    env = gym.make("mmftc/FaultTolerantVehicle-v0", action_mode="correction")

In a process that has not imported ``mmftc.envs`` (a fresh interpreter, a SubprocVecEnv worker
started by spawn or forkserver) write the id with its module, ``IMPORT_ENV_ID`` =
``"mmftc.envs:mmftc/FaultTolerantVehicle-v0"``: Gymnasium imports the module first.  The
package also declares ``register_envs`` as its ``gymnasium.envs`` entry point (the plugin hook
Gymnasium 0.26-0.29 called on ``import gymnasium``; Gymnasium >= 1.0 no longer reads it).

The spaces and the reward are in ``mmftc.envs.vehicle`` and docs/interop.md.
"""

from __future__ import annotations

import gymnasium as gym

from mmftc.envs.vehicle import (DEFAULT_FAMILY, OBS_BOUND, OBS_NAMES, OBS_SCALES, RENDER_MODES, RESET_OPTIONS,
                                FaultTolerantVehicleEnv, default_episode_steps, observation_scales)

ENV_ID = "mmftc/FaultTolerantVehicle-v0"
FAULTS_ENV_ID = "mmftc/FaultTolerantVehicleFaults-v0"
IMPORT_ENV_ID = f"mmftc.envs:{ENV_ID}"
"""``ENV_ID`` with the module that registers it: works in a process that never imported mmftc."""
IMPORT_FAULTS_ENV_ID = f"mmftc.envs:{FAULTS_ENV_ID}"

_ENTRY = "mmftc.envs.vehicle:FaultTolerantVehicleEnv"


def register_envs() -> None:
    """Register both ids (nothing if they are already registered): run on import, and the
    package's ``gymnasium.envs`` entry point."""
    fixed_steps, family_steps = default_episode_steps()
    if ENV_ID not in gym.registry:
        gym.register(id=ENV_ID, entry_point=_ENTRY, max_episode_steps=fixed_steps)
    if FAULTS_ENV_ID not in gym.registry:
        gym.register(id=FAULTS_ENV_ID, entry_point=_ENTRY, max_episode_steps=family_steps,
                     kwargs={"family": "default"})


register_envs()

__all__ = ["ENV_ID", "FAULTS_ENV_ID", "IMPORT_ENV_ID", "IMPORT_FAULTS_ENV_ID", "DEFAULT_FAMILY", "OBS_NAMES",
           "OBS_SCALES", "OBS_BOUND", "RENDER_MODES", "RESET_OPTIONS", "FaultTolerantVehicleEnv",
           "default_episode_steps", "observation_scales", "register_envs"]
