"""What a production car measures: sensor channels, the two sensor sets, and the sensor model.

A sensor set is either ``"ideal"`` (the controllers read the plant's control-oriented state
exactly, as the paper's simulation does) or ``"production"``: the signals a series car has,

    yaw_rate       the ESP gyro, rad/s (body frame)
    ax, ay         the ESP accelerometers, m/s² (specific force on the rolling body)
    wheel_speed    the four ABS wheel-speed sensors, rad/s of wheel spin [fl, fr, rl, rr]
    steer          the two rack position sensors of the steer-by-wire actuators, as road-wheel
                   angles [delta_f, delta_r], rad
    motor_torque   the four inverters' torque estimates from the motor currents, N·m

each a :class:`Channel`: white noise (a noise density), a bias, a gain error, quantisation, an
output rate and a latency.  The production figures and their sources are in docs/sensors.md.

The sensor model (:class:`SensorModel`) samples every channel at its own rate; what the
controller's computer holds at the control instant t_k is each channel's newest sample taken
no later than ``t_k - latency``, with its age.  Between control instants the true signal is
taken as linear between its values at the two instants (yaw rate, wheel speeds), or between
its value just after the new actuator outputs took effect at t_{k-1} and its value at t_k
(the accelerations, which jump with the steer: :meth:`SensorModel.after_actuation`), or as the
actuator output held over the period (steer, torque: the actuators' input is held over the
period).  A reading is::

    quantise((1 + gain_error) * value + bias + sigma * n),   sigma = noise_density * sqrt(rate / 2)

with n a standard normal draw (one per sample; a sample read twice is the same reading), that
is white noise of the given density over the channel's Nyquist band, and quantise the rounding
to a multiple of ``quantisation``.  The accelerometers are fixed to the sprung body: in a turn
it rolls by phi and the lateral one reads ``ay cos(phi) + g sin(phi)`` (the plant's roll angle
where its state has one, ``phi``; else none).
"""

from __future__ import annotations

import math
from collections import deque
from dataclasses import dataclass, field, replace
from typing import cast

import numpy as np

from mmftc.params import G

SENSOR_SETS = ("ideal", "production")
"""The named sensor sets."""

CHANNELS: dict[str, tuple[int, str, bool]] = {
    "yaw_rate": (1, "rad/s", False),
    "ax": (1, "m/s^2", False),
    "ay": (1, "m/s^2", False),
    "wheel_speed": (4, "rad/s", False),
    "steer": (2, "rad", True),
    "motor_torque": (4, "N·m", True),
}
"""Channel name -> (number of signals, unit, held): held channels are actuator outputs, constant
over a control period."""

CHANNEL_FIELDS = ("noise_density", "bias", "gain_error", "quantisation", "rate", "latency")
"""The settings of a channel, in the order of :class:`Channel`."""

MAX_LATENCY = 1.0
"""The longest latency a channel may have, s."""
MAX_RATE = 10_000.0
"""The highest output rate, Hz."""


@dataclass(frozen=True)
class Channel:
    """One kind of sensor signal (all of its signals alike; units those of ``CHANNELS``)."""

    noise_density: float = 0.0
    """White-noise density, unit/sqrt(Hz): a sample's standard deviation is
    ``noise_density * sqrt(rate / 2)``."""
    bias: float = 0.0
    """Constant offset of every reading, unit."""
    gain_error: float = 0.0
    """Scale-factor error: the reading is ``(1 + gain_error)`` times the value, plus the rest."""
    quantisation: float = 0.0
    """Resolution (least significant bit) of the reading, unit; 0: none."""
    rate: float = 100.0
    """Output rate, Hz: a new sample every ``1/rate`` seconds."""
    latency: float = 0.0
    """Time from a sample to its being available to the controller, s."""

    def __post_init__(self) -> None:
        for n in CHANNEL_FIELDS:
            v = getattr(self, n)
            if isinstance(v, bool) or not isinstance(v, (int, float)) or not math.isfinite(v):
                raise ValueError(f"Channel.{n} = {v!r} is not allowed: must be a finite number")
        for n in ("noise_density", "quantisation", "latency"):
            if getattr(self, n) < 0:
                raise ValueError(f"Channel.{n} = {getattr(self, n)!r} is not allowed: must be >= 0")
        if not 0.0 < self.rate <= MAX_RATE:
            raise ValueError(f"Channel.rate = {self.rate!r} is not allowed: must be in (0, {MAX_RATE:g}] Hz")
        if self.latency > MAX_LATENCY:
            raise ValueError(f"Channel.latency = {self.latency!r} is not allowed: must be <= {MAX_LATENCY:g} s")
        if not -0.5 <= self.gain_error <= 0.5:
            raise ValueError(f"Channel.gain_error = {self.gain_error!r} is not allowed: must be in [-0.5, 0.5]")

    @property
    def sigma(self) -> float:
        """Standard deviation of one sample's noise, unit."""
        return self.noise_density * math.sqrt(self.rate / 2.0)

    @property
    def variance(self) -> float:
        """Variance of one reading's error about its mean: the noise and the quantisation
        (uniform, ``q^2 / 12``), unit²."""
        return self.sigma ** 2 + self.quantisation ** 2 / 12.0


_DEG = math.pi / 180.0
_KMH = 1.0 / 3.6
WHEEL_RADIUS_FOR_CAN = 0.31
"""Wheel radius, m, used only to turn the CAN wheel-speed resolution (km/h) into rad/s."""

PRODUCTION: dict[str, Channel] = {
    # ESP-class gyro: 0.4 deg/s RMS (Bosch SMI7 article, eeNews Automotive 2014) over the 50 Hz band
    # of a 100 Hz output; residual offset 0.2 deg/s (assumed, after the ESP's offset learning);
    # 0.244 deg/s LSB (Toyota KINEMATICS.YAW_RATE, commaai/opendbc); 100 Hz, 10 ms (assumed).
    "yaw_rate": Channel(noise_density=0.4 * _DEG / math.sqrt(50.0), bias=0.2 * _DEG,
                        quantisation=0.244 * _DEG, rate=100.0, latency=0.010),
    # ESP-class accelerometers: 15 mg RMS over 50 Hz; offset 20 mg (the short-term drift the same
    # article names); 0.03589 m/s^2 LSB (Toyota KINEMATICS.ACCEL_X/Y); 100 Hz, 10 ms (assumed).
    "ax": Channel(noise_density=0.015 * G / math.sqrt(50.0), bias=0.02 * G, quantisation=0.03589,
                  rate=100.0, latency=0.010),
    "ay": Channel(noise_density=0.015 * G / math.sqrt(50.0), bias=0.02 * G, quantisation=0.03589,
                  rate=100.0, latency=0.010),
    # ABS active wheel-speed sensors: 0.01 km/h LSB at 80 Hz (Toyota WHEEL_SPEEDS, opendbc);
    # tone-wheel pitch errors as 0.05 rad/s of noise per sample (assumed, ~0.08 % at 20 m/s);
    # one frame of latency (assumed).
    "wheel_speed": Channel(noise_density=0.05 / math.sqrt(40.0), quantisation=0.01 * _KMH / WHEEL_RADIUS_FOR_CAN,
                           rate=80.0, latency=0.0125),
    # Rack position: the EPS motor-angle resolution 0.0573 deg (handwheel; Toyota
    # STEER_TORQUE_SENSOR.STEER_ANGLE, 50 Hz) over the 16:1 ratio; 0.01 deg of noise and a
    # 0.01 deg alignment offset (assumed); 80 Hz (Toyota STEER_ANGLE_SENSOR), one frame late.
    "steer": Channel(noise_density=0.01 * _DEG / math.sqrt(40.0), bias=0.01 * _DEG,
                     quantisation=0.0573 * _DEG / 16.0, rate=80.0, latency=0.0125),
    # Inverter torque estimate from the phase currents: +-3 % (the accuracy reported for
    # current-based PMSM torque estimation): a 2 % gain error and 2 N·m of noise; 0.5 N·m LSB;
    # 100 Hz, 10 ms (assumed).
    "motor_torque": Channel(noise_density=2.0 / math.sqrt(50.0), gain_error=0.02, quantisation=0.5,
                            rate=100.0, latency=0.010),
}
"""The production sensor set's channels (docs/sensors.md gives every figure and its source)."""


RESIDUAL_NOISE_SCALE = (1.0, 2.0)
"""Under production sensors, the factors (steer, motors) by which the recognizers widen their
residual scales (``Observation.noise_scale``): in fault-free driving the motors' residuals (what
the observer reads each motor delivered against its command) have an RMS of 2.6-6.5 N·m instead
of 1.4-2.5 N·m with the exact state, the steers' 0.015-0.023 deg instead of 0.004-0.014 deg
(docs/sensors.md), so the motor scale goes from 10 to 20 N·m and the steer scale (0.1 deg) stays."""


@dataclass(frozen=True)
class SensorSet:
    """A named set of channels (``ideal``: none, the exact state)."""

    name: str = "ideal"
    channels: dict[str, Channel] = field(default_factory=dict)
    noise_scale: tuple[float, float] | None = None
    """What the recognizers widen their residual scales by (steer, motors); None: 1 (ideal)."""

    def __post_init__(self) -> None:
        if self.name not in SENSOR_SETS:
            raise ValueError(f"SensorSet.name = {self.name!r} is not allowed: must be one of "
                             + ", ".join(repr(s) for s in SENSOR_SETS))
        if self.name == "production":
            missing = [c for c in CHANNELS if c not in self.channels]
            unknown = [c for c in self.channels if c not in CHANNELS]
            if missing or unknown:
                raise ValueError(f"SensorSet production: channels {missing or unknown} "
                                 f"{'missing' if missing else 'unknown'}; the channels are {', '.join(CHANNELS)}")
        elif self.channels or self.noise_scale is not None:
            raise ValueError("SensorSet ideal has no channels and no noise scale: it reads the exact state")
        if self.noise_scale is not None:
            f = tuple(self.noise_scale)
            if len(f) != 2 or not all(isinstance(x, (int, float)) and 0.01 <= x <= 100.0 for x in f):
                raise ValueError(f"SensorSet.noise_scale = {self.noise_scale!r} is not allowed: must be two "
                                 "factors (steer, motors) in [0.01, 100]")

    @property
    def production(self) -> bool:
        return self.name == "production"


def sensor_set(name: str = "ideal", overrides: dict[str, dict[str, float]] | None = None,
               noise_scale: tuple[float, float] | None = None) -> SensorSet:
    """The named set, with some channels' settings replaced (``{"yaw_rate": {"bias": 0.0}}``) and
    the recognizers' noise scale (production default :data:`RESIDUAL_NOISE_SCALE`).  Overrides need
    the production set; an unknown channel or setting raises ValueError naming the allowed ones."""
    if name not in SENSOR_SETS:
        raise ValueError(f"sensor set {name!r} is not allowed: must be one of "
                         + ", ".join(repr(s) for s in SENSOR_SETS))
    overrides = {k: v for k, v in (overrides or {}).items() if v}
    if name == "ideal":
        if overrides or noise_scale is not None:
            what = ", ".join(list(overrides) + (["noise_scale"] if noise_scale is not None else []))
            raise ValueError(f"{what} need set = 'production': the ideal set reads the exact state")
        return SensorSet("ideal")
    chans = dict(PRODUCTION)
    for ch, vals in overrides.items():
        if ch not in CHANNELS:
            raise ValueError(f"unknown sensor channel {ch!r}; the channels are {', '.join(CHANNELS)}")
        bad = [k for k in vals if k not in CHANNEL_FIELDS]
        if bad:
            raise ValueError(f"{ch}.{bad[0]} is not a channel setting; the settings are {', '.join(CHANNEL_FIELDS)}")
        try:
            chans[ch] = replace(chans[ch], **vals)
        except ValueError as e:
            raise ValueError(f"{ch}: {e}") from None
    scale = cast("tuple[float, float]", tuple(noise_scale)) if noise_scale is not None else RESIDUAL_NOISE_SCALE
    return SensorSet("production", chans, scale)


def quantise(value, q: float):
    """``value`` rounded to a multiple of ``q`` (unchanged where ``q`` is 0)."""
    if q <= 0.0:
        return np.asarray(value, dtype=float)
    return q * np.round(np.asarray(value, dtype=float) / q)


def imu_specific_force(ax: float, ay: float, phi: float) -> tuple[float, float]:
    """What accelerometers fixed to a body rolled by ``phi`` (rad, right side down positive, as
    in a left turn) read of the CG acceleration (ax, ay): ``ax`` and ``ay cos(phi) + g sin(phi)``
    (no pitch: the plant has none)."""
    return float(ax), float(ay * math.cos(phi) + G * math.sin(phi))


@dataclass(frozen=True)
class Truth:
    """The true value of every channel's signals at one control instant (the channels' order)."""

    yaw_rate: np.ndarray
    ax: np.ndarray
    ay: np.ndarray
    wheel_speed: np.ndarray
    steer: np.ndarray
    motor_torque: np.ndarray


@dataclass(frozen=True)
class Readings:
    """What the controller's computer holds at a control instant: each channel's values and the
    age of its newest sample (s).  A value may be NaN or infinite (a glitch)."""

    values: dict[str, np.ndarray]
    ages: dict[str, float]

    def __getitem__(self, channel: str) -> np.ndarray:
        return self.values[channel]

    def flat(self) -> dict[str, float]:
        """One number per signal, named for the record (``sens_yaw_rate``, ``sens_w_fl``, ...)."""
        out = {}
        for ch, v in self.values.items():
            for name, x in zip(signal_names(ch), np.atleast_1d(v)):
                out[f"sens_{name}"] = float(x)
        return out


def signal_names(channel: str) -> tuple[str, ...]:
    """The record's names of a channel's signals."""
    return {"yaw_rate": ("yaw_rate",), "ax": ("ax",), "ay": ("ay",),
            "wheel_speed": ("w_fl", "w_fr", "w_rl", "w_rr"), "steer": ("delta_f", "delta_r"),
            "motor_torque": ("T_fl", "T_fr", "T_rl", "T_rr")}[channel]


class SensorModel:
    """The production sensors over one run (it keeps the run's history and noise generator:
    ``reset`` starts a run again).

    >>> from mmftc.sensing.sensors import sensor_set
    >>> sm = SensorModel(sensor_set("production"), Ts=0.05, seed=1)
    """

    def __init__(self, sensors: SensorSet, Ts: float, seed: int = 0):
        if not sensors.production:
            raise ValueError("SensorModel needs the production sensor set")
        self.sensors = sensors
        self.Ts = float(Ts)
        self.seed = int(seed)
        n_hist = {c: int(math.ceil((ch.latency + 1.0 / ch.rate) / self.Ts)) + 3
                  for c, ch in sensors.channels.items()}
        self._n_hist = n_hist
        self.reset()

    def reset(self) -> None:
        self.rng = np.random.default_rng(self.seed)
        self._hist: dict[str, deque] = {c: deque(maxlen=n) for c, n in self._n_hist.items()}
        self._last: dict[str, tuple[int, np.ndarray]] = {}

    def after_actuation(self, values: dict[str, np.ndarray]) -> None:
        """The signals that jump when the actuators take their new outputs at the last instant
        (the accelerations), as they are just after it: the start of the next period's segment."""
        for c, v in values.items():
            hist = self._hist[c]
            if hist:
                t, left, _ = hist[-1]
                hist[-1] = (t, left, np.atleast_1d(np.asarray(v, dtype=float)).copy())

    def _value_at(self, channel: str, t: float, held: bool) -> np.ndarray:
        """The true signal at time t (within the history) from the values at the control instants."""
        hist = self._hist[channel]
        t0, v0, _ = hist[0]
        if t <= t0 + 1e-12:
            return v0
        prev = hist[0]
        for entry in hist:
            tk, vk, _ = entry
            if t <= tk + 1e-12:
                if held:
                    return vk        # the actuator output over (t_{k-1}, t_k] is recorded at t_k
                tp, vp, rp = prev
                start = vp if rp is None else rp     # just after the outputs changed at t_{k-1}
                w = (t - tp) / (tk - tp) if tk > tp else 1.0
                return start + w * (vk - start)
            prev = entry
        return hist[-1][1]

    def read(self, t: float, truth: Truth) -> Readings:
        """The readings at control instant t, given the true signals at t (call once per instant,
        in order)."""
        values, ages = {}, {}
        for c, ch in self.sensors.channels.items():
            n, _, held = CHANNELS[c]
            v = np.atleast_1d(np.asarray(getattr(truth, c), dtype=float)).copy()
            self._hist[c].append((float(t), v, None))
            dt = 1.0 / ch.rate
            j = int(math.floor((t - ch.latency) / dt + 1e-9))   # the newest sample available
            ts = j * dt
            last = self._last.get(c)
            if last is not None and last[0] == j:
                reading = last[1]
            else:
                val = self._value_at(c, ts, held)
                noise = self.rng.standard_normal(n) * ch.sigma if ch.sigma > 0 else 0.0
                reading = quantise((1.0 + ch.gain_error) * val + ch.bias + noise, ch.quantisation)
                self._last[c] = (j, reading)
            values[c] = reading.copy()
            ages[c] = max(float(t - ts), 0.0)
        return Readings(values=values, ages=ages)
