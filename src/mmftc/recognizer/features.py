"""The residual features of the paper's fuzzy recognizer: what compensation does not hide.

The paper matches the tracking errors (delta beta, delta alpha_f, kappa_fl) against the
typical mode set.  Under a fault-tolerant controller those errors vanish as soon as the
fault is compensated, so a recognizer that reads them stops recognising what it has
compensated.  What the actuators deliver against what they were asked for does not vanish:
the stuck-fault observer (eqs. 19-21) reads, every sample, the raw offset

    r_i = w_i - u_i                                                     (eq. 21)

of each actuator i (rad for the two steers, N·m for the four motors), w the delivered and u
the commanded input (the command healthy actuators could have delivered, ``reads_deliverable``).
Eq. (9), ``w = sigma u + Delta``, gives each actuator group g (steering: delta_f, delta_r;
motors: the four torques) three typical readings, with the magnitudes of Table 2:

    normal (N)                  r_i = 0
    loss of effectiveness (L)   r_i = (sigma_g - 1) u_i      sigma_steer = 0.5, sigma_motor = 0.1
    stuck (S, an offset)        r_i = Delta_g                Delta_steer = 0.01736 rad, Delta_motor = 298.4 N·m

Each reading h's misfit, in units of the residual that counts as one standard deviation
(``s_g``: 0.1 deg for a steer, 10 N·m for a motor), is smoothed over the samples,

    e_h(k) = sum_{i in g} ((r_i(k) - p_h,i(k)) / s_g)^2,    E_h <- (1 - b) E_h + b e_h(k)

and gives the reading's matching degree

    m_N = exp(-(E_N - min E)/2),  m_L = p_f g(D_L) exp(-(E_L - min E)/2),  m_S = p_f exp(-(E_S - min E)/2)

with the prior ``fault_prior`` p_f of a fault against normal and the excitation gate
``g(D) = 1 - exp(-D / distinct)`` on the smoothed distinctness ``D_L = sum ((sigma_g - 1) u_i / s_g)^2``
of the loss-of-effectiveness reading: a group asked for (next to) nothing loses nothing to a
loss of effectiveness, the data cannot tell that reading from normal, and it gets no weight.  A
group's **fault-type coordinate** is

    c_g = (m_S - m_L) / (m_N + m_L + m_S)   in [-1, 1]:  -1 loss of effectiveness, 0 normal, +1 stuck

Two more mechanisms: where the reading the memory holds likeliest misfits the newest sample by
more than ``change`` per actuator, the memory restarts from that sample (b = 1 once: a fault
that starts, changes or ends is followed at once, not over the smoothing's memory); and s_g^2 is
the larger of its floor and an estimate of the residual's noise (the mean squared residual about
the best reading, each sample's share capped at ``change``; ``noise_gain``).

The coordinate is a number without a unit, made of residuals in the actuators' own units against the
typical magnitudes: it does not scale with the speed, the tyre or the road (what a fault does to
the yaw rate does; what an actuator fails to deliver does not), and compensating a fault does
not make it vanish -- a steer that delivers half of what it is asked for delivers half of the
compensating command too.  The three features, in the paper's order of 3, 5 and 2 levels:

    x1 = c_steer                     steering: loss of effectiveness / normal / stuck
    x2 = c_steer + c_motor           both groups together, in [-2, 2]: the eight typical modes
                                     take five values (-2: both lose effectiveness, ..., +2: both stuck)
    x3 = c_motor                     motors

(x1 and x2 alone tell the eight modes apart; x3 states the motors' reading directly.)

Each actuator's residual smoothed with the same memory (restarted with it) is the offset the
stuck reading sees (``ResidualFeatures.offsets``): what the recognizer has the stuck modes
compensate.  Plain float arithmetic: a few numbers a sample, where numpy's per-call overhead
would be most of the cost.  The state is an immutable tuple per group.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from mmftc.faults import MOTOR_LOE_SIGMA, MOTOR_STUCK_DELTA, STEER_LOE_SIGMA, STEER_STUCK_DELTA

FEATURES = ("c_steer", "c_sum", "c_motor")
"""The residual features' names, in the order of the fuzzy system's inputs."""

GROUPS = ((0, 2, STEER_LOE_SIGMA, STEER_STUCK_DELTA), (2, 6, MOTOR_LOE_SIGMA, MOTOR_STUCK_DELTA))
"""Per actuator group: first and last + 1 actuator index, the typical sigma and Delta (Table 2)."""


@dataclass(frozen=True)
class ResidualFeatureConfig:
    """Settings of the residual features (module docstring)."""

    steer_scale: float = math.radians(0.1)
    """s_steer: the steer residual that counts as one standard deviation at least, rad."""
    torque_scale: float = 10.0
    """s_motor: the same for a motor, N·m (the fault-free model mismatch is below 5 N·m)."""
    smoothing: float = 0.4
    """b, the weight of the newest sample in the smoothed misfits, in (0, 1]."""
    fault_prior: float = 0.8
    """Prior of a faulty reading against the normal one (1), in (0, 1]."""
    distinct: float = 2.0
    """D0 of the excitation gate g(D) = 1 - exp(-D / D0) on the loss-of-effectiveness reading."""
    change: float = 9.0
    """A change of the fault: where the reading the memory holds likeliest misfits the newest sample
    by more than this per actuator (scaled squared, 9: three standard deviations), the memory
    restarts from that sample (b = 1 once); inf: never."""
    noise_gain: float = 0.05
    """Weight of the newest sample in the noise estimate (0: the scales stay s_g); over the first
    1 / noise_gain samples the estimate is their plain mean."""

    def __post_init__(self) -> None:
        for n in ("steer_scale", "torque_scale", "distinct", "change"):
            v = getattr(self, n)
            if not (isinstance(v, (int, float)) and not math.isnan(v) and v > 0
                    and (n == "change" or math.isfinite(v))):
                raise ValueError(f"ResidualFeatureConfig.{n} = {v!r} is not allowed: must be a finite number > 0"
                                 + (" (or inf)" if n == "change" else ""))
        for n in ("smoothing", "fault_prior"):
            v = getattr(self, n)
            if not (isinstance(v, (int, float)) and 0.0 < v <= 1.0):
                raise ValueError(f"ResidualFeatureConfig.{n} = {v!r} is not allowed: must be in (0, 1]")
        v = self.noise_gain
        if not (isinstance(v, (int, float)) and 0.0 <= v < 1.0):
            raise ValueError(f"ResidualFeatureConfig.noise_gain = {v!r} is not allowed: must be in [0, 1)")


def misfits(r, u, i0: int, i1: int, sigma: float, delta: float, scale: float):
    """e_N, e_L, e_S and the distinctness d_L of one sample for the actuators i0..i1-1 (scaled squares)."""
    eN = eL = eS = dL = 0.0
    for i in range(i0, i1):
        ri, ui = float(r[i]), float(u[i])
        pL = (sigma - 1.0) * ui
        eN += (ri / scale) ** 2
        eL += ((ri - pL) / scale) ** 2
        eS += ((ri - delta) / scale) ** 2
        dL += (pL / scale) ** 2
    return eN, eL, eS, dL


def degrees(E, dL: float, fault_prior: float, distinct: float) -> tuple[float, float, float]:
    """m_N, m_L, m_S from the smoothed misfits (E_N, E_L, E_S) and the LoE reading's distinctness."""
    lo = min(E[0], E[1], E[2])
    mN = math.exp(-0.5 * (E[0] - lo))
    mL = fault_prior * (1.0 - math.exp(-dL / distinct)) * math.exp(-0.5 * (E[1] - lo))
    mS = fault_prior * math.exp(-0.5 * (E[2] - lo))
    return mN, mL, mS


def coordinate(m) -> float:
    """c = (m_S - m_L) / (m_N + m_L + m_S)."""
    return (m[2] - m[1]) / (m[0] + m[1] + m[2])


class ResidualFeatures:
    """x = [c_steer, c_steer + c_motor, c_motor] from the actuator residuals, one sample at a time::

        f = ResidualFeatures()
        s = f.initial_state()
        x, s = f.update(s, residual, u_cmd)     # residual, u_cmd: the six actuators, SI units

    The state holds per group the smoothed misfits E_N, E_L, E_S, the smoothed distinctness D_L,
    the noise estimate (the variance of one actuator's residual about the best reading, at least
    s_g^2), the number of samples seen, and each actuator's residual smoothed with the same memory
    (restarted with it): the offset the stuck reading is matched to (``offsets``).
    """

    names = FEATURES

    def __init__(self, config: ResidualFeatureConfig | None = None):
        self.config = config or ResidualFeatureConfig()
        c = self.config
        self._floor = (float(c.steer_scale) ** 2, float(c.torque_scale) ** 2)

    def initial_state(self) -> tuple[tuple[float, ...], ...]:
        """No evidence yet: every misfit zero, the noise at its floor (one tuple per group)."""
        return tuple((0.0, 0.0, 0.0, 0.0, v, 0.0) + (0.0,) * (i1 - i0)
                     for v, (i0, i1, _, _) in zip(self._floor, GROUPS))

    def group_degrees(self, state) -> tuple[tuple[float, float, float], ...]:
        """(m_N, m_L, m_S) of each group."""
        c = self.config
        return tuple(degrees(g[:3], g[3], float(c.fault_prior), float(c.distinct)) for g in state)

    def offsets(self, state) -> np.ndarray:
        """Each actuator's smoothed residual (6,), SI units: the stuck offset it reads."""
        return np.array([v for g in state for v in g[6:]])

    def coordinates(self, state) -> tuple[float, float]:
        """(c_steer, c_motor) of a state."""
        ms, mm = self.group_degrees(state)
        return coordinate(ms), coordinate(mm)

    def update(self, state, residual, u_cmd, trust: float = 1.0) -> tuple[np.ndarray, tuple]:
        """The features after one more sample, and the new state.  ``trust`` (``Residual.trust``,
        in [0, 1]) weighs the sample in every smoothing (b -> b trust, the weighted form of the
        exponential filter): 0 leaves the memory as it was."""
        r = np.asarray(residual, dtype=float)
        u = np.asarray(u_cmd, dtype=float)
        if r.shape != (6,) or u.shape != (6,):
            raise ValueError(f"residual and u_cmd must have 6 entries, got {r.shape} and {u.shape}")
        c = self.config
        b0, gain, change = float(c.smoothing), float(c.noise_gain), float(c.change)
        rows = []
        for (i0, i1, sig, dl), floor, g in zip(GROUPS, self._floor, state):
            n = i1 - i0
            var = g[4]
            eN, eL, eS, dL = misfits(r, u, i0, i1, sig, dl, math.sqrt(var))
            e = (eN, eL, eS)
            m = degrees(g[:3], g[3], float(c.fault_prior), float(c.distinct))
            held = max(range(3), key=m.__getitem__)
            b = (1.0 if e[held] > change * n else b0) * trust
            E = tuple((1.0 - b) * g[h] + b * e[h] for h in range(3))
            D = (1.0 - b) * g[3] + b * dL
            # the noise: one actuator's squared residual about the best reading, each sample's
            # share capped at the change threshold (a change is not noise); a plain mean at first
            count = g[5] + trust
            a = (max(gain, 1.0 / count) if gain > 0.0 and count > 0.0 else 0.0) * trust
            best = min(e) / n * var
            var = max(floor, (1.0 - a) * var + a * min(best, change * var))
            off = tuple((1.0 - b) * g[6 + j] + b * float(r[i]) for j, i in enumerate(range(i0, i1)))
            rows.append((E[0], E[1], E[2], D, var, count) + off)
        new = tuple(rows)
        cs, cm = self.coordinates(new)
        return np.array([cs, cs + cm, cm]), new
