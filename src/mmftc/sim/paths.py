"""Reference paths for closed-loop manoeuvres, and the driver that follows them.

A :class:`Path` is a dense polyline in the ground frame (x forward along the
initial heading, y to the left), with optional *gates*: the lanes a vehicle
must keep its body inside (the ISO 3888-2 cones).  Two standard paths ship:

* :func:`iso3888_2` -- the severe lane change (obstacle avoidance) track of
  ISO 3888-2: five sections of 12, 13.5, 11, 12.5 and 12 m (61 m), lane widths
  1.1 W + 0.25, W + 1 and 1.3 W + 0.25 (at most 3 m) for a body width W, the
  side lane 1 m to the left of the entry lane.  Our reading of the figure: the
  entry and exit lanes share their right-hand boundary.  The path the driver
  is given runs along the lane centres and changes lane with a half-cosine
  that starts ``extension`` metres before the end of one lane and ends the same
  distance inside the next (1.5 m by default: the centre line then stays within
  0.08 m of the lane centre at the cones, while the peak curvature is 40 %
  lower than a change confined to the 13.5 m gap).
* :func:`circle` -- a straight approach, then a circle of given radius (the
  constant-radius steady-state circular test of ISO 4138).

:class:`PathFollower` is a pure-pursuit driver (Coulter 1992): it steers the
front road wheels toward the point of the path one preview distance
``max(min_preview, preview_time * v)`` ahead of the point nearest the CG,
``delta = atan(2 L sin(eta) / l_d)``, with ``eta`` the bearing of that point in
the body frame.  It is the driver of the closed loop: its steer becomes the
reference the controllers track, exactly like a scripted steer.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np


@dataclass(frozen=True)
class Gate:
    """A lane the body must stay inside: x from ``x0`` to ``x1``, y from ``y_low`` to ``y_high``, m."""

    name: str
    x0: float
    x1: float
    y_low: float
    y_high: float


@dataclass(frozen=True, eq=False)
class Path:
    """A polyline path with its cumulative arc length; ``gates`` for lane checks."""

    name: str
    x: np.ndarray
    y: np.ndarray
    gates: tuple[Gate, ...] = ()
    center: tuple[float, float] | None = None
    """A circle's centre, where the path is one (for the steady-state circle criteria)."""
    radius: float | None = None
    s: np.ndarray = field(init=False, repr=False)
    """Cumulative arc length at each point, m (computed from x and y)."""

    def __post_init__(self):
        x = np.asarray(self.x, dtype=float)
        y = np.asarray(self.y, dtype=float)
        if x.shape != y.shape or x.ndim != 1 or len(x) < 2:
            raise ValueError("a path needs at least two points, x and y of equal length")
        if not (np.all(np.isfinite(x)) and np.all(np.isfinite(y))):
            raise ValueError("path points must be finite")
        seg = np.hypot(np.diff(x), np.diff(y))
        if np.any(seg <= 0):
            raise ValueError("consecutive path points must differ")
        object.__setattr__(self, "x", x)
        object.__setattr__(self, "y", y)
        object.__setattr__(self, "s", np.concatenate([[0.0], np.cumsum(seg)]))

    @property
    def length(self) -> float:
        return float(self.s[-1])

    def point_at(self, s: float) -> tuple[float, float]:
        return float(np.interp(s, self.s, self.x)), float(np.interp(s, self.s, self.y))

    def nearest(self, X: float, Y: float, lo: int = 0, hi: int | None = None) -> tuple[int, float]:
        """Index of the nearest vertex between ``lo`` and ``hi``, and the arc length of the nearest
        point on the two segments around it."""
        hi = len(self.x) if hi is None else min(hi, len(self.x))
        d2 = (self.x[lo:hi] - X) ** 2 + (self.y[lo:hi] - Y) ** 2
        i = lo + int(np.argmin(d2))
        best_s, best_d = self.s[i], d2[i - lo]
        for j in (i - 1, i):
            if 0 <= j < len(self.x) - 1:
                ex, ey = self.x[j + 1] - self.x[j], self.y[j + 1] - self.y[j]
                L2 = ex * ex + ey * ey
                u = min(1.0, max(0.0, ((X - self.x[j]) * ex + (Y - self.y[j]) * ey) / L2))
                px, py = self.x[j] + u * ex, self.y[j] + u * ey
                d = (px - X) ** 2 + (py - Y) ** 2
                if d < best_d:
                    best_d, best_s = d, self.s[j] + u * math.sqrt(L2)
        return i, float(best_s)

    def lateral_error(self, X, Y) -> np.ndarray:
        """Distance from each point (X, Y) to the path, m (vectorised; for metrics)."""
        X = np.atleast_1d(np.asarray(X, dtype=float))
        Y = np.atleast_1d(np.asarray(Y, dtype=float))
        ax, ay = self.x[:-1], self.y[:-1]
        ex, ey = np.diff(self.x), np.diff(self.y)
        L2 = ex * ex + ey * ey
        out = np.empty(len(X))
        for k in range(len(X)):
            u = np.clip(((X[k] - ax) * ex + (Y[k] - ay) * ey) / L2, 0.0, 1.0)
            out[k] = math.sqrt(float(np.min((ax + u * ex - X[k]) ** 2 + (ay + u * ey - Y[k]) ** 2)))
        return out


def _cosine_blend(x, x0, x1, y0, y1):
    u = np.clip((x - x0) / (x1 - x0), 0.0, 1.0)
    return y0 + (y1 - y0) * 0.5 * (1.0 - np.cos(math.pi * u))


def iso3888_2_lanes(width: float) -> tuple[Gate, Gate, Gate]:
    """The three cone lanes of ISO 3888-2 for a body width ``width`` (left lane change)."""
    w1 = 1.1 * width + 0.25
    w3 = width + 1.0
    w5 = min(1.3 * width + 0.25, 3.0)
    return (Gate("entry lane", 0.0, 12.0, 0.0, w1),
            Gate("side lane", 25.5, 36.5, w1 + 1.0, w1 + 1.0 + w3),
            Gate("exit lane", 49.0, 61.0, 0.0, w5))


def iso3888_2(width: float, approach: float = 30.0, run_out: float = 40.0, extension: float = 1.5,
              direction: int = 1, spacing: float = 0.25) -> Path:
    """The ISO 3888-2 track and its centre-line path (see the module docstring).

    The vehicle starts ``approach`` metres before the first cone, on the entry lane's centre
    line; ``direction`` = -1 mirrors the track (a change to the right)."""
    if width <= 0 or approach < 0 or run_out < 0 or not (0 <= extension <= 6.0):
        raise ValueError("iso3888_2: width > 0, approach and run_out >= 0, extension in [0, 6] m")
    if direction not in (1, -1):
        raise ValueError("iso3888_2: direction must be 1 (left) or -1 (right)")
    g1, g3, g5 = iso3888_2_lanes(width)
    c1, c3, c5 = [(g.y_low + g.y_high) / 2 for g in (g1, g3, g5)]
    x = np.arange(-approach, 61.0 + run_out + spacing / 2, spacing)
    y = np.where(x < 31.0,
                 _cosine_blend(x, g1.x1 - extension, g3.x0 + extension, c1, c3),
                 _cosine_blend(x, g3.x1 - extension, g5.x0 + extension, c3, c5))
    # the ground frame starts on the entry lane's centre line: shift so the start is y = 0
    y = y - c1
    gates = tuple(Gate(g.name, g.x0, g.x1, g.y_low - c1, g.y_high - c1) for g in (g1, g3, g5))
    if direction == -1:
        y = -y
        gates = tuple(Gate(g.name, g.x0, g.x1, -g.y_high, -g.y_low) for g in gates)
    return Path("iso3888-2", x + approach, y, tuple(Gate(g.name, g.x0 + approach, g.x1 + approach,
                                                          g.y_low, g.y_high) for g in gates))


def circle(radius: float, approach: float = 10.0, laps: float = 3.0, direction: int = 1,
           spacing: float = 0.25) -> Path:
    """A straight of ``approach`` metres, then ``laps`` laps of a circle of ``radius`` (left for
    ``direction`` = 1), tangent to the straight."""
    if not (radius > 0 and approach >= 0 and laps > 0):
        raise ValueError("circle: radius > 0, approach >= 0 and laps > 0")
    if direction not in (1, -1):
        raise ValueError("circle: direction must be 1 (left) or -1 (right)")
    xs = np.arange(0.0, approach, spacing)
    n = max(8, int(math.ceil(laps * 2 * math.pi * radius / spacing)))
    th = np.linspace(0.0, laps * 2 * math.pi, n + 1)
    xc = approach + radius * np.sin(th)
    yc = direction * radius * (1.0 - np.cos(th))
    return Path(f"circle-{radius:g}m", np.concatenate([xs, xc]), np.concatenate([np.zeros_like(xs), yc]),
                center=(approach, direction * radius), radius=radius)


def from_points(points) -> Path:
    """A path through the given (x, y) points, m, joined by straight segments."""
    pts = np.asarray(points, dtype=float)
    if pts.ndim != 2 or pts.shape[1] != 2 or len(pts) < 2:
        raise ValueError("path points: give at least two [x, y] pairs")
    return Path("points", pts[:, 0], pts[:, 1])


@dataclass(frozen=True, eq=False)
class PathFollower:
    """A pure-pursuit driver on ``path`` (see the module docstring).  It reads the vehicle's
    position, heading and speed, so the loop passes it the plant state: ``steer(t, state)``
    with state ``[X, Y, psi, vx, ...]`` (the plant's layout).  ``reset()`` before each run."""

    path: Path
    wheelbase: float
    preview_time: float = 0.8
    min_preview: float = 4.0
    steer_max: float = math.radians(30.0)
    needs_state: bool = True
    _hint: list = field(default_factory=lambda: [None], compare=False, repr=False)

    def reset(self) -> None:
        self._hint[0] = None

    def __call__(self, t: float, state=None) -> float:
        if state is None:
            raise ValueError("the path-following driver needs the vehicle state")
        X, Y, psi, vx = float(state[0]), float(state[1]), float(state[2]), float(state[3])
        hint = self._hint[0]
        if hint is None:
            i, s_near = self.path.nearest(X, Y)
        else:   # search forward from where the vehicle was (a circle passes the same points again)
            i, s_near = self.path.nearest(X, Y, max(0, hint - 8), hint + 400)
        self._hint[0] = i
        ld = max(self.min_preview, self.preview_time * max(vx, 0.0))
        tx, ty = self.path.point_at(s_near + ld)
        dx, dy = tx - X, ty - Y
        eta = math.atan2(-math.sin(psi) * dx + math.cos(psi) * dy, math.cos(psi) * dx + math.sin(psi) * dy)
        dist = max(math.hypot(dx, dy), 1e-6)
        delta = math.atan2(2.0 * self.wheelbase * math.sin(eta), dist)
        return float(min(self.steer_max, max(-self.steer_max, delta)))
