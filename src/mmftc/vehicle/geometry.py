"""Where the wheels are, and the kinematics of the slip angles: the one home of each.

Wheels are numbered 0 fl, 1 fr, 2 rl, 3 rr (``params.WHEELS``).  Body frame: x forward, y to
the left, origin at the CG.

* :func:`wheel_position`: wheel i at (l_f, +-t_w/2) in front, (-l_r, +-t_w/2) behind, the left
  wheels (fl, rl) at +t_w/2; :func:`wheel_positions` gives the four as arrays.
* :func:`slip_angles`: the axle slip angles of the control model from the motion of the body
  and the steer angles (a rigid body, small angles)::

      alpha_f = delta_f - beta - l_f gamma / v
      alpha_r = delta_r - beta + l_r gamma / v

  with ``delta_f = delta_r = 0`` the steer-free slip angles (the xi coordinates the LQR-MPC
  predicts in).
* :func:`kinematic_steer`: the same relation solved for the steer angles (the steer in force read
  from a state that holds the slip angles)::

      delta_f = beta + alpha_f + l_f gamma / v
      delta_r = beta + alpha_r - l_r gamma / v

Each is written once, as a plain function of scalars that numpy arrays pass through as well (the
numpy reference paths call it), and compiled from that same definition for the numba kernels
(``*_jit``, ``mmftc._jit.njit``; without numba the plain function itself).
"""

from __future__ import annotations

import numpy as np

from mmftc._jit import njit


def wheel_position(i, lf, lr, track):
    """(x, y) of wheel i (0 fl, 1 fr, 2 rl, 3 rr) from the CG in the body frame, m."""
    x = lf if i < 2 else -lr
    y = 0.5 * track if i % 2 == 0 else -0.5 * track
    return x, y


def wheel_positions(body) -> tuple[np.ndarray, np.ndarray]:
    """(x_w, y_w), (4,) each: every wheel's :func:`wheel_position` for a ``VehicleParams`` (fl, fr,
    rl, rr)."""
    xy = [wheel_position(i, body.lf, body.lr, body.track) for i in range(4)]
    return np.array([p[0] for p in xy]), np.array([p[1] for p in xy])


def slip_angles(beta, gamma, v, lf, lr, delta_f=0.0, delta_r=0.0):
    """(alpha_f, alpha_r): the axle slip angles at sideslip beta, yaw rate gamma and speed v
    (no floor: the caller's) with the road-wheel steer angles (delta_f, delta_r), rad."""
    return delta_f - beta - lf * gamma / v, delta_r - beta + lr * gamma / v


def kinematic_steer(beta, gamma, alpha_f, alpha_r, v, lf, lr):
    """(delta_f, delta_r): the steer angles that give the slip angles (alpha_f, alpha_r) at
    (beta, gamma, v), the inverse of :func:`slip_angles`."""
    return beta + alpha_f + lf * gamma / v, beta + alpha_r - lr * gamma / v


wheel_position_jit = njit(cache=True)(wheel_position)
slip_angles_jit = njit(cache=True)(slip_angles)
kinematic_steer_jit = njit(cache=True)(kinematic_steer)

__all__ = ["wheel_position", "wheel_positions", "slip_angles", "kinematic_steer", "wheel_position_jit",
           "slip_angles_jit", "kinematic_steer_jit"]
