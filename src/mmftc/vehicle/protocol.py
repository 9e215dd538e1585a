"""The plant protocol: what the closed loop needs of a vehicle model.

The closed loop (``mmftc.sim.loop.simulate``) drives any object with these members; mmftc's
8DOF model (``mmftc.vehicle.plant.Plant``) is one, an FMU behind ``[plant] fmu`` in a
scenario (``mmftc.sim.fmuplant.FMUPlant``) is another.

The plant state is a 1-D float array.  Its first six entries are, in this order,

    X, Y, psi, vx, vy, gamma

(position and heading on the ground, m, m, rad; velocity of the CG in the body frame, m/s;
yaw rate, rad/s): the loop reads the speed ``vx`` and the spin check reads ``vy`` and
``gamma``, and a path-following driver reads ``X, Y, psi``.  What follows is the plant's own
business; ``state_names`` names every entry, and each becomes a column of the trajectory
record.

Per control period k the loop calls, in this order::

    x      = plant.measure(s, u_prev)               # 8 control-oriented states
    ax, ay = plant.accelerations(s, u_prev, mu4)    # IMU: CG acceleration, body frame
    fz     = plant.vertical_loads(s)                # 4 wheel loads, recorded (NaN if unknown)
    s      = plant.step(s, u_act, mu4, Ts)          # integrate over Ts, inputs held

where ``u_prev`` is what the actuators delivered over the last period, ``u_act`` what they
deliver over this one (``[delta_f, delta_r, T_fl, T_fr, T_rl, T_rr]``: road-wheel steer
angles in rad and wheel torques in N·m) and ``mu4`` the road friction under each wheel
``[fl, fr, rl, rr]``.  ``initial_state(speed)`` starts a run: straight-ahead motion at
``speed`` m/s.

A plant may keep its own run state (an FMU does): the loop always passes back the state the
plant last returned, never branches, and calls ``initial_state`` once at the start of every
run.  ``measure`` and ``accelerations`` see the inputs being applied because the slip angles
and the tyre forces depend on them.

Sign conventions (ISO 8855, the vehicle axis system; mmftc's plant, ``Plant.wheel_kinematics``):
x forward, y to the left, z up; yaw rate ``gamma`` and heading ``psi`` positive turning left
(counter-clockwise seen from above); sideslip ``beta = atan2(vy, vx)``; road-wheel steer angles
positive to the left; a wheel's slip angle ``alpha = -atan(v_t / |v_l|)``, with ``v_l``, ``v_t``
its velocity along and across the wheel (so a front slip angle is positive in a left turn); its
slip ratio ``kappa = (omega r - v_l) / |v_l|``, positive under drive; wheel torques positive
driving; ``ax``, ``ay`` the CG's acceleration in the body frame (``ay`` positive in a left turn).

A plant whose steer is a servo state (it follows the command with its own dynamics) reports
through ``measure`` the slip angles at the steer it has at that instant, which is what its
tyres feel; the loop's ``u_prev`` is then only what was asked.  For a car without a rear steer
the scenario's layout is ``front-steer-only``: the controllers' model has no rear-steer column
and the actuator limits hold ``delta_r`` at 0, so the plant is never asked for one.  The loop
starts a run with the actuators at the plant's own speed-holding torques where it has the optional
method ``speed_hold_torques(speed) -> (4,)`` (the CommonRoad adapter finds them for its model),
else at those of the scenario's ``[vehicle]`` car (``vehicle.reference.speed_hold_torques``), which
do not hold a plant of other resistances exactly.
"""

from __future__ import annotations

from typing import Protocol, runtime_checkable

import numpy as np

KINEMATIC_STATE_NAMES: tuple[str, ...] = ("X", "Y", "psi", "vx", "vy", "gamma")
"""The first six entries of every plant state, in this order."""



@runtime_checkable
class PlantProtocol(Protocol):
    """A vehicle model the closed loop can drive (see the module's text for the contract)."""

    state_names: tuple[str, ...]
    """A name for every entry of the state; the first six are ``KINEMATIC_STATE_NAMES``."""

    def initial_state(self, speed: float) -> np.ndarray:
        """The state at t = 0: straight ahead at ``speed`` m/s, the wheels rolling freely."""
        ...

    def step(self, s: np.ndarray, u: np.ndarray, mu: np.ndarray, dt: float) -> np.ndarray:
        """The state after ``dt`` seconds with the six actuator values ``u`` and the friction
        ``mu`` (per wheel) held."""
        ...

    def measure(self, s: np.ndarray, u: np.ndarray) -> np.ndarray:
        """x = [beta, gamma, alpha_f, alpha_r, kappa_fl, kappa_fr, kappa_rl, kappa_rr] at ``s``
        with the inputs ``u`` applied (alpha_f, alpha_r: the axle means)."""
        ...

    def accelerations(self, s: np.ndarray, u: np.ndarray, mu: np.ndarray) -> tuple[float, float]:
        """The CG acceleration (ax, ay) in the body frame, m/s², as an IMU would read it."""
        ...

    def vertical_loads(self, s: np.ndarray) -> np.ndarray:
        """The four wheel loads [fl, fr, rl, rr], N (NaN where the plant does not give them)."""
        ...


def check_plant(plant) -> None:
    """A TypeError naming what ``plant`` lacks to be a plant, or None."""
    missing = [m for m in ("initial_state", "step", "measure", "accelerations", "vertical_loads")
               if not callable(getattr(plant, m, None))]
    names = getattr(plant, "state_names", None)
    if names is None:
        missing.append("state_names")
    if missing:
        raise TypeError(f"{type(plant).__name__} is not a plant: it lacks {', '.join(missing)} "
                        "(see mmftc.vehicle.protocol.PlantProtocol)")
    assert names is not None        # else "state_names" is in missing, raised above
    if tuple(names[:6]) != KINEMATIC_STATE_NAMES:
        raise TypeError(f"{type(plant).__name__}.state_names must begin with "
                        f"{', '.join(KINEMATIC_STATE_NAMES)} (got {', '.join(map(str, names[:6]))})")
