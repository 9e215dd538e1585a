"""Offset-free tracking: a state disturbance estimated from the one-step prediction errors.

No LQR-MPC of the bank has integral action, and the stuck-fault observer (eqs. 19-21) estimates
input offsets only, which only the stuck modes use.  Where the controller's model is not the car
(another mass, inertia, axle positions or tyres), the prediction is off by a nearly constant
amount in a steady turn, and every controller keeps a steady tracking error.  Following the
offset-free MPC of Pannocchia and Rawlings (AIChE J. 49(2), 2003) and Maeder, Borrelli and Morari
(Automatica 45(10), 2009), the step model is augmented with a constant state disturbance d,

    xi(k+1) = Phi xi(k) + B_xi w(k) + g + d,        d(k+1) = d(k),

on beta, gamma and the four slip ratios, with the slip-angle entries of d set from the kinematics
(d_alpha_f = -d_beta - l_f d_gamma / v, d_alpha_r = -d_beta + l_r d_gamma / v) so that d never
moves the model's two invariants (docs/model.md); and an output disturbance y on the two slip
angles, x = xi + S w + y, for what the kinematics of the model's own geometry leave (another
axle position reads the same beta and gamma as other slip angles).  Both are estimated by a
first-order observer on the innovation e of the corrected prediction,

    d(k) = d(k-1) + a g e        (beta, gamma, kappa; the slip angles kinematically)
    y(k) = y(k-1) + a g r        (r: e on the slip angles less its kinematic part)

with C = I (the state is measured), n_d = n_x: the augmented system is detectable
(rank [[I - Phi, -I], [I, 0]] = 2 n_x).  Both enter through the step model's affine term and its
initial state (``ControllerBank.prepare``: g + d + (I - Phi) y and xi(0) + y, which is x = xi + y
at every predicted sample), so every mode's QP, its constraints and the observer see the corrected
prediction, and at a steady state where the prediction is right the tracking error is what the
weights give in the matched case.

Faults are the modes' to compensate, not the disturbance's to learn.  Two things keep them apart:

* the innovation is the one of the delivered input the controller believes in, w = sigma u + Delta
  (its recognizer's weights and magnitudes, :meth:`BankController.believed_delivery`; u itself for
  a controller that knows no faults), and it is taken ``delay`` samples late, with the belief of
  now: a recognizer sees a fault a few samples after its onset, so by then the fault's first
  samples are explained by it and not learned.  A late innovation is taken against the estimate
  it was made with, e - (d_now - d_then) - (y_now - y_then), so the delay makes no overshoot;
* the rate is a times the lowest gate g over those samples, g in [0, 1] the controller's belief in
  healthy actuators (1 less the largest faulty mode's weight for the MMFTCS; 1 for a controller
  that knows no faults), and none where g fell below one half: under a fault believed, d is held.

Where the recognizer reads a model mismatch as a small fault, the belief explains part of the
innovation and d learns the rest; as d grows the residuals the recognizer reads shrink, so d comes
to explain it all and the belief goes back to the normal mode.  The state is explicit and
immutable, as the observer's.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from mmftc.control.lqr_mpc import StepModel
from mmftc.control.scaling import Scaling

_PHYSICAL = np.array([0, 1, 4, 5, 6, 7])
"""The entries of d estimated from the innovation: beta, gamma and the four slip ratios."""


@dataclass(frozen=True)
class DisturbanceConfig:
    enabled: bool = True
    """Estimate the disturbance and correct the prediction with it (False: the paper's LQR-MPC)."""
    gain: float = 0.1
    """a of the observer, in (0, 1]: the share of this sample's prediction error added to d (0.1:
    a time constant of about 10 samples, 0.5 s at Ts = 50 ms)."""
    bound: float = 0.5
    """|d_i| is kept below this many of the state's nominal ranges (``Scaling.x_scale``) per step."""
    delay: int = 5
    """Samples an innovation waits before it is learned (longer than a recognizer takes to see a
    fault: 0.25 s at Ts = 50 ms); 0 learns at once."""
    fault_gate: float = 0.0
    """The least gate the observer learns with: the controller's belief that its actuators are
    healthy (``BankController.healthy_belief``) raised to at least this.  0: a believed fault holds
    the estimate (its mode compensates it); from 0.5 the estimate keeps learning under a believed
    fault, from the innovation of the believed delivery, so that a mismatch of the plant is not
    frozen in with a fault read from it (docs/controllers.md, "A plant that is not the model")."""

    def __post_init__(self) -> None:
        if not isinstance(self.enabled, bool):
            raise ValueError(f"DisturbanceConfig.enabled = {self.enabled!r} is not allowed: must be true or false")
        if not (math.isfinite(self.gain) and 0.0 < self.gain <= 1.0):
            raise ValueError(f"DisturbanceConfig.gain = {self.gain!r} is not allowed: must be in (0, 1]")
        if not (math.isfinite(self.bound) and self.bound > 0.0):
            raise ValueError(f"DisturbanceConfig.bound = {self.bound!r} is not allowed: must be > 0")
        if not (isinstance(self.delay, int) and not isinstance(self.delay, bool) and 0 <= self.delay <= 100):
            raise ValueError(f"DisturbanceConfig.delay = {self.delay!r} is not allowed: must be an integer in 0..100")
        if not (math.isfinite(self.fault_gate) and 0.0 <= self.fault_gate <= 1.0):
            raise ValueError(f"DisturbanceConfig.fault_gate = {self.fault_gate!r} is not allowed: must be in [0, 1]")


@dataclass(frozen=True)
class DisturbanceState:
    d: np.ndarray
    """The estimated state disturbance per step, in xi coordinates (8), SI units."""
    y: np.ndarray
    """The estimated output disturbance (8; nonzero on the slip angles only), rad."""
    pending: tuple | None = None
    """(xi, corrected step model, command) of the last sample, waiting for the next measurement."""
    waiting: tuple = ()
    """The samples not yet learned, oldest first: (xi, step model, command, next x, gate, d then, y then)."""


class DisturbanceObserver:
    """Estimates d and y from the innovations; see the module docstring."""

    def __init__(self, scaling: Scaling, lf: float, lr: float, S, config: DisturbanceConfig | None = None,
                 u_max=None):
        self.config = config or DisturbanceConfig()
        self.lf, self.lr = float(lf), float(lr)
        self.S = np.asarray(S, dtype=float)
        self.limit = self.config.bound * np.asarray(scaling.x_scale, dtype=float)
        self.u_max = None if u_max is None else np.asarray(u_max, dtype=float)
        self._s = (float(self.S[2, 0]), float(self.S[3, 1]))
        if np.count_nonzero(self.S) != np.count_nonzero(self._s):
            raise ValueError("DisturbanceObserver: S must map delta_f to alpha_f and delta_r to alpha_r only")
        self._lim_p, self._lim_a = self.limit[_PHYSICAL], self.limit[2:4]

    def initial_state(self) -> DisturbanceState:
        return DisturbanceState(d=np.zeros(8), y=np.zeros(8))

    def innovation(self, xi, m: StepModel, w, x) -> np.ndarray:
        """x less the one-step prediction from (xi, m) with the delivered input w."""
        e = np.asarray(x, dtype=float) - (m.Phi @ xi + m.B_xi @ w + m.g)
        e[2] -= self._s[0] * w[0]            # S w, written out (S maps the steers to the slip angles)
        e[3] -= self._s[1] * w[1]
        return e

    def delivered(self, u, belief) -> np.ndarray:
        """The delivered input a belief (sigma, Delta) gives for the command u, within the limits."""
        if belief is None:
            return np.asarray(u, dtype=float)
        w = np.asarray(belief[0], dtype=float) * u + np.asarray(belief[1], dtype=float)
        return w if self.u_max is None else np.minimum(np.maximum(w, -self.u_max), self.u_max)

    def update(self, state: DisturbanceState, x, gate: float = 1.0, belief=None) -> DisturbanceState:
        """Take the measurement x(k): queue the sample it completes, and learn the one ``delay``
        samples old with the belief of now, at the rate a times the lowest gate since."""
        if state.pending is None:
            return state
        xi, m, u = state.pending
        gate = min(max(float(gate), self.config.fault_gate, 0.0), 1.0)
        waiting = state.waiting + ((xi, m, u, np.asarray(x, dtype=float).copy(), gate, state.d, state.y),)
        if len(waiting) <= self.config.delay:
            return DisturbanceState(d=state.d, y=state.y, waiting=waiting)
        (xi0, m0, u0, x1, g0, d0, y0), waiting = waiting[0], waiting[1:]
        gate = g0
        for w in waiting:
            gate = min(gate, w[4])
        if gate < 0.5:                 # a fault was believed since: held
            return DisturbanceState(d=state.d, y=state.y, waiting=waiting)
        rate = self.config.gain * gate
        e = self.innovation(xi0, m0, self.delivered(u0, belief), x1) - (state.d - d0) - (state.y - y0)
        v = max(float(m0.v), 2.0)
        lp, la = self._lim_p, self._lim_a
        d, y = state.d.copy(), state.y.copy()
        d[_PHYSICAL] = np.minimum(np.maximum(d[_PHYSICAL] + rate * e[_PHYSICAL], -lp), lp)
        d[2] = -d[0] - self.lf * d[1] / v
        d[3] = -d[0] + self.lr * d[1] / v
        r = (e[2] + e[0] + self.lf * e[1] / v, e[3] + e[0] - self.lr * e[1] / v)   # e on alpha less its kinematics
        for i, ri in zip((2, 3), r):
            y[i] = min(max(y[i] + rate * ri, -la[i - 2]), la[i - 2])
        return DisturbanceState(d=d, y=y, waiting=waiting)

    def record(self, state: DisturbanceState, xi, model: StepModel, u) -> DisturbanceState:
        """Remember this sample (its xi, the corrected step model and the command sent)."""
        return DisturbanceState(d=state.d, y=state.y, waiting=state.waiting,
                                pending=(np.array(xi, dtype=float), model, np.array(u, dtype=float)))
