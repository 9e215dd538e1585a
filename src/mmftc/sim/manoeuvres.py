"""Driver steer inputs as functions of time (road-wheel angle, rad)."""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np


@dataclass(frozen=True)
class Constant:
    """A fixed steer angle."""

    angle: float

    def __call__(self, t: float) -> float:
        return self.angle


@dataclass(frozen=True)
class Step:
    """A step steer (ISO 7401 style): zero until ``start``, a linear ramp over ``rise_time``, then held."""

    angle: float
    start: float = 0.5
    rise_time: float = 0.15

    def __call__(self, t: float) -> float:
        if t <= self.start:
            return 0.0
        if self.rise_time <= 0 or t >= self.start + self.rise_time:
            return self.angle
        return self.angle * (t - self.start) / self.rise_time


@dataclass(frozen=True)
class Sine:
    """``offset + angle sin(2 pi f (t - start))`` from ``start``, for ``cycles`` periods (None: forever).

    Zero before ``start``; the offset ramps in linearly over ``rise_time`` from ``start``, and is
    held after the last cycle."""

    angle: float
    frequency: float
    start: float = 0.0
    cycles: float | None = None
    offset: float = 0.0
    rise_time: float = 0.0

    def __call__(self, t: float) -> float:
        tau = t - self.start
        if tau < 0:
            return 0.0
        off = self.offset if self.rise_time <= 0 or tau >= self.rise_time else self.offset * tau / self.rise_time
        if self.cycles is not None and tau * self.frequency > self.cycles:
            return off
        return off + self.angle * math.sin(2.0 * math.pi * self.frequency * tau)


@dataclass(frozen=True)
class Table:
    """Linear interpolation in a table of (time, angle); held beyond its ends."""

    times: tuple[float, ...]
    angles: tuple[float, ...]

    def __call__(self, t: float) -> float:
        return float(np.interp(t, self.times, self.angles))


@dataclass(frozen=True)
class SineWithDwell:
    """The sine-with-dwell steer of FMVSS 126 / UN R140, as a road-wheel angle.

    ``angle sin(2 pi f (t - start))`` for three quarters of a period, held at its (negative)
    peak for ``dwell`` seconds, then the last quarter back to zero; zero before ``start`` and
    after the completion of steer (COS) at ``start + 1/f + dwell``.  Defaults: 0.7 Hz, 500 ms.
    A negative angle steers right first.
    """

    angle: float
    frequency: float = 0.7
    dwell: float = 0.5
    start: float = 0.5

    @property
    def reversal(self) -> float:
        """When the steer changes sign (between the first and second peaks), s."""
        return self.start + 0.5 / self.frequency

    @property
    def completion(self) -> float:
        """Completion of steer (COS), s."""
        return self.start + 1.0 / self.frequency + self.dwell

    def __call__(self, t: float) -> float:
        tau = t - self.start
        three_q = 0.75 / self.frequency
        if tau < 0 or tau >= 1.0 / self.frequency + self.dwell:
            return 0.0
        w = 2.0 * math.pi * self.frequency
        if tau < three_q:
            return self.angle * math.sin(w * tau)
        if tau < three_q + self.dwell:
            return -self.angle
        return self.angle * math.sin(w * (tau - self.dwell))
