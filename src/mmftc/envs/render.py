"""The environment's ``rgb_array`` frame: a bird's-eye view of the car and the actuators.

Drawn with matplotlib's Agg canvas into a numpy array (off-screen; no window, no pyplot, so
no global figure state):

- left: the car seen from above at its plant position and heading (X, Y, psi), its wheels
  turned by the steer angles the actuators deliver, an arrow on each wheel for its torque
  (drive forward, brake backward, length |T| / T_max), and the path so far; the view follows
  the car;
- right: the six actuator outputs as bars, each divided by its limit (δ_f, δ_r in degrees,
  the four torques in N·m written on the bars).
"""

from __future__ import annotations

import math

import numpy as np

FRAME_SIZE = (400, 640)
"""The frame's (height, width), pixels."""
_DPI = 80
_VIEW = (15.0, 13.5)       # half the follow view's width and height, m

_LABELS = ("δ_f", "δ_r", "T_fl", "T_fr", "T_rl", "T_rr")


def _rot(psi: float) -> np.ndarray:
    c, s = math.cos(psi), math.sin(psi)
    return np.array([[c, -s], [s, c]])


def frame(path_xy: np.ndarray, pose: tuple[float, float, float], u_act: np.ndarray, u_scale: np.ndarray,
          body, title: str = "") -> np.ndarray:
    """One H x W x 3 uint8 frame (``FRAME_SIZE``).

    ``path_xy``: (n, 2) positions so far, m; ``pose``: (X, Y, psi) now; ``u_act``: the six
    actuator outputs [delta_f, delta_r, T_fl, T_fr, T_rl, T_rr]; ``u_scale``: what each is
    divided by in the bars (the actuator limits); ``body``: the vehicle's ``VehicleParams``
    (lf, lr, track, width, overhangs); ``title``: a line of text over the view."""
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure
    from matplotlib.patches import Polygon

    h, w = FRAME_SIZE
    fig = Figure(figsize=(w / _DPI, h / _DPI), dpi=_DPI)
    canvas = FigureCanvasAgg(fig)
    ax = fig.add_axes((0.06, 0.08, 0.58, 0.84))
    bars = fig.add_axes((0.72, 0.16, 0.26, 0.76))

    X, Y, psi = (float(v) if math.isfinite(float(v)) else 0.0 for v in pose)
    u = np.nan_to_num(np.asarray(u_act, dtype=float), nan=0.0)
    R = _rot(psi)
    centre = np.array([X, Y])

    # the path so far and the car body
    p = np.asarray(path_xy, dtype=float).reshape(-1, 2)
    if len(p):
        ax.plot(p[:, 0], p[:, 1], color="0.45", lw=1.5, zorder=1)
    front, rear = body.lf + body.overhang_front, body.lr + body.overhang_rear
    half_w = body.width / 2
    outline = np.array([[front, half_w], [-rear, half_w], [-rear, -half_w], [front, -half_w]])
    ax.add_patch(Polygon(outline @ R.T + centre, closed=True, fc="#9ecae1", ec="#08519c", lw=1.2, zorder=2))

    # the wheels: turned by the steer angles, an arrow for the torque
    r = body.r
    wheel = np.array([[r, 0.12], [-r, 0.12], [-r, -0.12], [r, -0.12]])
    t_max = max(float(u_scale[2]), 1e-9)
    hubs = ((body.lf, body.track / 2, u[0], u[2]), (body.lf, -body.track / 2, u[0], u[3]),
            (-body.lr, body.track / 2, u[1], u[4]), (-body.lr, -body.track / 2, u[1], u[5]))
    for hx, hy, steer, torque in hubs:
        Rw = R @ _rot(steer)
        hub = centre + R @ np.array([hx, hy])
        colour = "#cb181d" if torque > 0 else "#2171b5" if torque < 0 else "0.2"
        ax.add_patch(Polygon(wheel @ Rw.T + hub, closed=True, fc="0.15", ec=colour, lw=1.5, zorder=3))
        length = 2.5 * max(-1.0, min(1.0, torque / t_max))
        if abs(length) > 1e-3:
            d = Rw @ np.array([length, 0.0])
            ax.arrow(hub[0], hub[1], d[0], d[1], width=0.06, head_width=0.3,
                     head_length=min(0.4, abs(length) / 2), length_includes_head=True, color=colour, zorder=4)
    ax.set_xlim(X - _VIEW[0], X + _VIEW[0])
    ax.set_ylim(Y - _VIEW[1], Y + _VIEW[1])
    ax.set_aspect("equal", adjustable="box")
    ax.grid(True, color="0.85", lw=0.6)
    ax.set_xlabel("X, m", fontsize=8)
    ax.set_ylabel("Y, m", fontsize=8)
    ax.tick_params(labelsize=7)
    ax.set_title(title, fontsize=9, loc="left")

    # the actuators, each divided by its limit
    scale = np.where(np.asarray(u_scale, dtype=float) > 0, np.asarray(u_scale, dtype=float), 1.0)
    norm = np.clip(u / scale, -1.2, 1.2)
    colours = ["#6a51a3", "#6a51a3"] + ["#cb181d" if t >= 0 else "#2171b5" for t in u[2:]]
    idx = np.arange(6)
    bars.bar(idx, norm, color=colours)
    bars.axhline(0.0, color="0.3", lw=0.8)
    bars.set_ylim(-1.25, 1.25)
    values = [f"{math.degrees(u[0]):.1f}°", f"{math.degrees(u[1]):.1f}°"] + [f"{t:.0f}" for t in u[2:]]
    bars.set_xticks(idx, [f"{n}\n{v}" for n, v in zip(_LABELS, values)], fontsize=6)
    bars.tick_params(axis="y", labelsize=7)
    bars.set_ylabel("actuator / limit (T in N·m)", fontsize=8)

    canvas.draw()
    img = np.asarray(canvas.buffer_rgba())[..., :3]
    out = np.ascontiguousarray(img, dtype=np.uint8)
    if out.shape[:2] != FRAME_SIZE:      # a backend rounding the size differently: pad or crop
        fixed = np.full((h, w, 3), 255, dtype=np.uint8)
        hh, ww = min(h, out.shape[0]), min(w, out.shape[1])
        fixed[:hh, :ww] = out[:hh, :ww]
        out = fixed
    return out
