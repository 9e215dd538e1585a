"""The fault-tolerant controller set: one LQR-MPC per typical operating mode, and the observer.

Per sample the bank linearises the model once (all modes share it: the model is
affine in u, and a mode only changes how the input is delivered), takes the
measured state into steer-free coordinates, and solves the QPs of the modes
asked for.  The terminal weights come from a Riccati schedule: solved once per
mode and grid speed (``MPCConfig.speed_step``) and road friction, at the straight-
ahead design point, then cached.
"""

from __future__ import annotations

import hashlib
import pickle
from collections import OrderedDict
from collections.abc import Iterable, Iterator, Mapping
from dataclasses import dataclass, field
from typing import TYPE_CHECKING

import numpy as np

from mmftc._jit import use_compiled
from mmftc.control.base import Status
from mmftc.control.lqr_mpc import (LQRMPC, STATUS_OK, LQRDesign, MPCConfig, MPCResult, StepModel,
                                   design_lqr, predict_free, predict_over_delay, step_model)
from mmftc.control.disturbance import DisturbanceConfig, DisturbanceObserver
from mmftc.control.observer import ObserverConfig, StuckFaultObserver
from mmftc.control.problem import QPModes, QPSample, QPShared
from mmftc.control.scaling import Scaling
from mmftc.faults import TypicalMode, typical_modes
from mmftc.params import Vehicle
from mmftc.vehicle import kernels
from mmftc.vehicle.model import ModelParams, kinematic_steer, steer_map
from mmftc.vehicle.plant import quasi_static_loads

if TYPE_CHECKING:     # imported where used (ControllerBank.__init__), for the compiled path
    from mmftc.control import fastqp, riccati


QP_METHODS = ("auto", "condensed", "riccati")
SHARED_DESIGNS_MAX = 4096
"""Most LQR designs the process keeps for all its banks (:func:`shared_design`; a design is about
2 kB, so at most about 8 MB)."""
_SHARED_DESIGNS: OrderedDict[tuple, LQRDesign] = OrderedDict()


def design_identity(vehicle: Vehicle, Ts: float, mpc: MPCConfig, scaling: Scaling, compiled: bool) -> str:
    """What a bank's LQR designs depend on besides the design point (the sigmas, the grid speed and
    the friction), as a digest: two banks with the same identity design every point alike."""
    blob = pickle.dumps((vehicle, float(Ts), mpc, scaling, bool(compiled)), protocol=4)
    return hashlib.blake2b(blob, digest_size=16).hexdigest()


def shared_design(key: tuple, make) -> LQRDesign:
    """The design of ``key`` (a bank's :func:`design_identity` and its design point) from the
    process's cache, or ``make()`` stored there read-only (least recently used dropped beyond
    :data:`SHARED_DESIGNS_MAX`): the runs of a campaign on one car and controller design each point
    once per worker, not once per run."""
    d = _SHARED_DESIGNS.get(key)
    if d is not None:
        _SHARED_DESIGNS.move_to_end(key)
        return d
    d = make()
    for v in vars(d).values():
        if isinstance(v, np.ndarray):
            v.flags.writeable = False
    _SHARED_DESIGNS[key] = d
    if len(_SHARED_DESIGNS) > SHARED_DESIGNS_MAX:
        _SHARED_DESIGNS.popitem(last=False)
    return d


@dataclass(frozen=True)
class BankConfig:
    mpc: MPCConfig = field(default_factory=MPCConfig)
    observer: ObserverConfig = field(default_factory=ObserverConfig)
    disturbance: DisturbanceConfig = field(default_factory=DisturbanceConfig)
    """Offset-free tracking: the state disturbance estimate added to the step model (``disturbance.py``)."""
    loads_from_imu: bool = True
    """Linearise the tyres at the loads the measured accelerations imply (eq. 4's F_z); False: static loads."""
    stiffness: str = "secant"
    """'secant': eqs. (4), (6) with the Magic Formula's F(x)/x at the measured slips, so the model's
    forces are right at the operating point; 'origin': the slopes at zero slip."""
    compiled: bool | None = None
    """None (the default): the global switch ``mmftc._jit.use_compiled()`` decides; True/False pins
    one path (read when the bank is built).  Compiled: the linearisation in one call
    (``kernels.linearise``) and every mode's QP assembled in one call, the solver skipped where
    the unconstrained optimum is feasible (``fastqp.py``); reference: numpy throughout
    (``step_model`` with scipy's ZOH, each mode's ``LQRMPC.solve``), the same commands to
    round-off (tested)."""

    qp_method: str = "auto"
    """How the compiled path solves each mode's QP: 'condensed' (``fastqp.py``: the dense QP over the
    6 rho inputs, O(rho^3), DAQP where a constraint binds), 'riccati' (``riccati.py``: the stage
    structure, a Riccati recursion and a dual active-set method on its factors, O(rho)), or 'auto':
    condensed up to ``riccati.CONDENSED_MAX_HORIZON`` samples, riccati beyond (docs/performance.md).
    The same commands either way, to round-off (tested); the reference path ignores it."""
    active_set_warm_start: bool = False
    """'riccati': start a mode's active-set solve from its last active set (the same optimum).  Off
    by default: it saves iterations, not time, since each active constraint costs one O(rho) solve
    either way (measured in docs/performance.md).  The condensed path's DAQP always starts from its
    workspace's last working set."""

    def __post_init__(self) -> None:
        if self.stiffness not in ("secant", "origin"):
            raise ValueError(f"BankConfig.stiffness = {self.stiffness!r} is not allowed: must be 'secant' or 'origin'")
        if self.qp_method not in QP_METHODS:
            raise ValueError(f"BankConfig.qp_method = {self.qp_method!r} is not allowed: must be one of "
                             + ", ".join(repr(m) for m in QP_METHODS))


@dataclass(frozen=True)
class StepContext:
    """What every mode's controller shares at one sample."""

    model: StepModel
    mp: ModelParams | None
    """The linearised model's constants (None on the compiled path, which does not build them)."""
    xi0: np.ndarray
    xi_ref: np.ndarray
    """The reference at the horizon's end, k+rho, in xi coordinates (the terminal cost's)."""
    ref: np.ndarray
    """The reference R_r at k+1..k+rho, (rho, 8)."""
    steer_now: np.ndarray
    v: float
    mu: float
    lims: np.ndarray | None = None
    """The soft limits on the eight predicted states at this sample, scaled (the envelope at the
    told friction and the speed, ``envelope.py``); None: the bank's static ones."""
    mu4: np.ndarray | None = None
    """The friction at each wheel at this sample (the observation's ``mu_wheels``, or ``mu`` at all
    four)."""
    umax: np.ndarray | None = None
    """The limits at this sample (12, SI): on the commands (the actuators'), then on what the actuators
    deliver (the wheel torques at most what the tyres pass on, ``EnvelopeConfig.torque_limits``);
    None: the actuators' on both."""
    xi_now: np.ndarray | None = None
    """Under an actuation delay (``MPCConfig.delay_steps``): the measured state at k in xi coordinates,
    while ``xi0`` and ``steer_now`` are predicted over the delay, where the QP starts (what the
    observers record is this one); None: no delay, ``xi0`` is the measured state."""

    @property
    def xi_measured(self) -> np.ndarray:
        """The measured state at k in xi coordinates (``xi_now``, or ``xi0`` without a delay)."""
        return self.xi0 if self.xi_now is None else self.xi_now


SIGMA_STEP = 0.05
"""Resolution of the effectiveness a design is made for when the magnitudes are estimated: the
Riccati schedule is cached per mode, grid speed, road friction and sigma rounded to this step."""
_PP_CACHE_MAX = 4096
"""Most stacks of estimated-sigma designs ``ControllerBank`` keeps (emptied when full)."""
_RAW_CACHE_MAX = 512
"""Most stacks ``ControllerBank`` keeps by the estimated sigmas as given (emptied when full)."""


class Solutions(Mapping):
    """The commands of the modes a compiled solve was asked for, as arrays in the order of ``modes``:
    ``U`` (M, 6), ``status``, ``slack`` and ``iterations`` (M); read as a mapping mode ->
    :class:`MPCResult` (built when asked for), so that a blend of every mode takes the arrays and
    no result object is made per mode (``MMFTCSController.combine``)."""

    __slots__ = ("modes", "U", "status", "slack", "iterations", "_row", "_worst")

    def __init__(self, modes: list[int], U: np.ndarray, status: np.ndarray, slack: np.ndarray,
                 iterations: np.ndarray, worst: Status | None = None):
        self.modes, self.U, self.status, self.slack, self.iterations = modes, U, status, slack, iterations
        self._row: dict[int, int] | None = None
        self._worst = worst

    @property
    def worst(self) -> Status:
        """The largest status of the modes (``Status.OK`` where every QP was solved)."""
        if self._worst is None:
            self._worst = Status(int(self.status.max())) if len(self.modes) else Status.OK
        return self._worst

    def __getitem__(self, mode: int) -> MPCResult:
        if self._row is None:
            self._row = {n: i for i, n in enumerate(self.modes)}
        i = self._row[mode]
        return MPCResult(u=self.U[i], status=Status(int(self.status[i])), slack=float(self.slack[i]),
                         iterations=int(self.iterations[i]))

    def __iter__(self) -> Iterator[int]:
        return iter(self.modes)

    def __len__(self) -> int:
        return len(self.modes)


class ControllerBank:
    def __init__(self, vehicle: Vehicle, Ts: float, config: BankConfig | None = None,
                 modes: dict[int, TypicalMode] | None = None):
        self.vehicle = vehicle
        self.Ts = Ts
        self.config = config or BankConfig()
        self.scaling = Scaling.for_vehicle(vehicle)
        self.modes = dict(modes or typical_modes(vehicle.layout))
        self.controllers: dict[int, LQRMPC] = {}
        for n, mode in self.modes.items():
            f = mode.fault()
            self.controllers[n] = LQRMPC(vehicle, Ts, sigma=f.sigma,
                                         offset_mask=tuple(d != 0.0 for d in f.delta),
                                         config=self.config.mpc, scaling=self.scaling, name=f"mode-{n}")
        self.S = steer_map(vehicle.limits.rear_steer)
        """The steer map of the car's layout (delta_r's column zero without a rear steer)."""
        self.observer = StuckFaultObserver(self.scaling, vehicle.limits.u_max, self.config.observer, self.S)
        self.disturbance = DisturbanceObserver(self.scaling, vehicle.body.lf, vehicle.body.lr, self.S,
                                               self.config.disturbance, vehicle.limits.u_max)
        self._designs: dict[tuple, LQRDesign] = {}
        self._static_mp: dict[float, ModelParams] = {}
        self._compiled = use_compiled(self.config.compiled)
        self._design_id = design_identity(vehicle, Ts, self.config.mpc, self.scaling, self._compiled)
        """:func:`design_identity` of this bank (its designs come from :func:`shared_design`)."""
        from mmftc.control import fastqp, riccati
        self._fast = fastqp if self._compiled else None
        self._fast_ws: dict[int, fastqp.BankWorkspace] = {}
        self.qp_method = riccati.resolve_method(self.config.qp_method, self.config.mpc.horizon)
        """The compiled path's QP method for this horizon: 'condensed' or 'riccati'."""
        self._ric = riccati if self._compiled and self.qp_method == "riccati" else None
        self._ric_ws: dict[int, riccati.RiccatiWorkspace] = {}
        self._warm: dict[int, np.ndarray] = {}
        self._last_feas: np.ndarray | None = None
        self.warm_start = bool(self.config.active_set_warm_start)
        """Start each mode's active-set solve from its last active set (a cache: the same optimum)."""
        self._fast_stack: dict[tuple, tuple] = {}
        self._pp_cache: dict[tuple, np.ndarray] = {}
        """The stacks of designs for estimated sigmas (``_solve_compiled``), by grid speed, friction and
        the rounded sigmas of the rows that are not the modes' own."""
        self._raw_cache: dict[tuple, tuple[np.ndarray, np.ndarray, np.ndarray]] = {}
        """The (sigma, P, weights) stacks of ``_solve_compiled`` by the estimated sigmas as given
        (before clipping and rounding), so that a sample with the sigmas of one before it pays a
        dict lookup."""
        self._zeros_cache: dict[int, tuple[np.ndarray, np.ndarray]] = {}
        """Read-only zeros per number of modes (``_zeros``)."""
        self._qw_cache: dict[tuple, np.ndarray] = {}
        self._lost_sigma = float(self.config.mpc.stuck_steer_sigma)
        self.shared: QPShared = self.controllers[next(iter(self.controllers))].problem.shared
        """What every mode's QP shares (``control/problem.py``), as the compiled kernels take it."""
        self._lims_cache: dict[tuple, np.ndarray] = {}
        self._umax = np.asarray(vehicle.limits.u_max, dtype=float)
        self._tq = np.empty(4)
        self._mu4 = np.empty(4)
        self.envelope_handovers = 0
        """'riccati': the modes of the last solve handed to the condensed QP because their beta or
        gamma left the envelope (the active set holds the slip limits only)."""
        self._lin = kernels if self._compiled else None
        self._lin_p = kernels.pack(vehicle) if self._compiled else None
        self._lin_flags = (bool(self.config.loads_from_imu), self.config.stiffness == "secant")
        """``kernels.linearise``'s switches: loads from the IMU, secant stiffness."""

    # ------------------------------------------------------------------
    def grid_speed(self, v: float) -> float:
        """The speed of the Riccati schedule nearest v (``MPCConfig.speed_step``, at least one step)."""
        step = self.config.mpc.speed_step
        return max(round(v / step) * step, step)

    def design(self, mode: int, v: float, mu: float, sigma=None) -> LQRDesign:
        """The mode's LQR at grid speed nearest v and friction mu to 0.001 (cached in the bank and,
        through :func:`shared_design`, for every bank of the process with the same
        :func:`design_identity`); ``sigma``: design for these effectivenesses instead of the mode's own
        (rounded to ``SIGMA_STEP`` for the cache)."""
        v_grid = self.grid_speed(v)
        key: tuple[int | tuple[float, ...], float, float]       # (the mode or its sigma, v, mu)
        if sigma is None:
            key = (mode, v_grid, round(mu, 3))
            sig = self.controllers[mode].sigma
        else:
            lo = self.config.mpc.min_sigma
            sig = tuple([max(round(float(s) / SIGMA_STEP) * SIGMA_STEP, lo) for s in sigma])
            key = (sig, v_grid, round(mu, 3))
        d = self._designs.get(key)
        if d is None:
            def make() -> LQRDesign:      # a function of the key alone (the friction as rounded)
                mp = ModelParams.from_vehicle(self.vehicle, mu=key[2])
                m = step_model(np.zeros(8), v_grid, mp, self.Ts, self._compiled)
                return design_lqr(m, sig, self.scaling, mp, self.config.mpc, self.vehicle.limits.rear_steer, key[2])
            point = (tuple(float(s) for s in sig), "own" if sigma is None else "rounded", v_grid, key[2])
            d = self._designs[key] = shared_design((self._design_id,) + point, make)
        return d

    def envelope_limits(self, v: float, mu: float) -> np.ndarray:
        """(8,) the envelope's limits on the predicted states at speed v and friction mu, scaled
        (``EnvelopeConfig.limits``; cached per grid speed and friction, like the Riccati schedule)."""
        key = (self.grid_speed(v), round(float(mu), 3))
        lim = self._lims_cache.get(key)
        if lim is None:
            si = self.config.mpc.envelope.limits(self.vehicle, key[1], key[0])
            lim = self._lims_cache[key] = np.ascontiguousarray(
                np.minimum(si / np.asarray(self.scaling.x_scale), 1e30))
        return lim

    def tyre_torques(self, ax: float, ay: float, mu4, share: float | None = None) -> np.ndarray:
        """(4,) ``EnvelopeConfig.torque_limits`` at these accelerations and wheel frictions (``share``:
        instead of ``torque_friction``): ``kernels.torque_limits`` on the compiled path, into a buffer
        this method owns (copy it to keep it past the next call), the numpy reference otherwise."""
        env = self.config.mpc.envelope
        if self._lin is None or not env.enabled:
            return env.torque_limits(self.vehicle, ax, ay, mu4, share)
        self._lin.torque_limits(self._lin_p, float(ax), float(ay), mu4,
                                float(env.torque_friction if share is None else share),
                                float(self.vehicle.limits.torque_max), self._tq)
        return self._tq

    def static_params(self, mu: float) -> ModelParams:
        """The control model's constants at static loads and friction mu (cached)."""
        key = round(mu, 3)
        mp = self._static_mp.get(key)
        if mp is None:
            mp = self._static_mp[key] = ModelParams.from_vehicle(self.vehicle, mu=mu)
        return mp

    def prepare(self, obs, ref_path=None, disturbance=None, in_flight=None, belief=None) -> StepContext:
        """Linearise at the measured state; take it and the reference into xi coordinates.
        ``ref_path``: the reference at k+1..k+rho, (rho, 8); None holds ``obs.ref`` over the horizon.
        ``disturbance``: (d, y), the estimated state and output disturbances (8 each, offset-free
        tracking, ``disturbance.py``): g becomes g + d + (I - Phi) y and xi(0) becomes xi(0) + y, so
        that the prediction is x = xi + S w + y throughout; None: none.
        ``in_flight``: (D, 6) the commands sent but not yet delivered that the actuators apply over
        k..k+D-1 (``lqr_mpc.in_flight_commands``), delivered as ``belief`` (sigma, Delta) says (None:
        as commanded): the QP starts from the state predicted over them (``predict_over_delay``,
        ``StepContext.xi_now`` keeps the measured one); None or empty: no delay.
        (Compiled, ``kernels.linearise``, on the compiled path: then ``StepContext.mp`` is None.)"""
        x = np.asarray(obs.x, dtype=float)
        rho = self.config.mpc.horizon
        if ref_path is None:
            ref_path = np.broadcast_to(np.asarray(obs.ref, dtype=float), (rho, 8))
        ref_path = np.ascontiguousarray(ref_path, dtype=float)
        if ref_path.shape != (rho, 8):
            raise ValueError(f"ref_path has shape {ref_path.shape}, the horizon needs {(rho, 8)}")
        split = obs.mu_wheels
        if split is None:
            mu4 = self._mu4
            mu4.fill(float(obs.mu))
        else:
            mu4 = np.ascontiguousarray(split, dtype=float)
        lims = self.envelope_limits(obs.v, obs.mu)
        umax = np.concatenate((self._umax, self._umax))
        umax[8:] = self.tyre_torques(obs.ax, obs.ay, mu4)
        if self._lin is not None:
            ref = np.ascontiguousarray(ref_path[-1])
            Phi, Bxi, g = np.empty((8, 8)), np.empty((8, 6)), np.empty(8)
            xi0, xi_ref, steer = np.empty(8), np.empty(8), np.empty(2)
            self._lin.linearise(self._lin_p, x, float(obs.v), float(obs.ax), float(obs.ay), mu4,
                                float(self.Ts), *self._lin_flags, ref, Phi, Bxi, g, xi0, xi_ref, steer)
            if disturbance is not None:
                d, y = disturbance
                g += d + y - Phi @ y
                xi0 += y
            m = StepModel(Phi=Phi, B_xi=Bxi, g=g, v=float(obs.v))
            xi_now = None
            if in_flight is not None and len(in_flight):
                xi_now = xi0
                xi0, steer = self._over_delay(m, xi0, steer, in_flight, belief)
            return StepContext(model=m, mp=None, xi0=xi0,
                               xi_ref=xi_ref, ref=ref_path, steer_now=steer,
                               v=float(obs.v), mu=float(obs.mu), lims=lims, umax=umax, mu4=mu4, xi_now=xi_now)
        fz = quasi_static_loads(obs.ax, obs.ay, self.vehicle.body) if self.config.loads_from_imu else None
        if fz is None and self.config.stiffness == "origin" and split is None:
            mp = self.static_params(obs.mu)
        else:
            mp = ModelParams.from_vehicle(self.vehicle, mu=obs.mu if split is None else mu4, Fz=fz,
                                          x_operating=x if self.config.stiffness == "secant" else None)
        m = step_model(x, obs.v, mp, self.Ts, False)
        steer = kinematic_steer(x, obs.v, mp)
        xi0 = x - self.S @ steer
        if disturbance is not None:
            d, y = disturbance
            m = StepModel(Phi=m.Phi, B_xi=m.B_xi, g=m.g + d + y - m.Phi @ y, v=m.v)
            xi0 = xi0 + y
        ref = ref_path[-1]
        v = max(obs.v, mp.v_min)
        xi_ref = ref.copy()
        xi_ref[2] = -ref[0] - mp.lf * ref[1] / v
        xi_ref[3] = -ref[0] + mp.lr * ref[1] / v
        steer, xi_now = steer[:2], None
        if in_flight is not None and len(in_flight):
            xi_now = xi0
            xi0, steer = self._over_delay(m, xi0, steer, in_flight, belief)
        return StepContext(model=m, mp=mp, xi0=xi0, xi_ref=xi_ref, ref=ref_path, steer_now=steer,
                           v=float(obs.v), mu=float(obs.mu), lims=lims, umax=umax, mu4=mu4, xi_now=xi_now)

    def _over_delay(self, m: StepModel, xi0, steer, in_flight, belief):
        """``predict_over_delay`` with the actuators' magnitude and steer-rate limits."""
        sig, dl = (None, None) if belief is None else belief
        return predict_over_delay(m, xi0, steer, in_flight, sig, dl, self._umax, self.shared.steer_step)

    def solve(self, ctx: StepContext, modes: Iterable[int], delta_hat, magnitudes=None) -> Mapping[int, MPCResult]:
        """Each named mode's LQR-MPC command.  ``magnitudes``: (sigma, Delta_u), arrays (len(modes), 6)
        in the order of ``modes``: design and solve each mode for those magnitudes at this sample
        (the fault estimate's); None: each mode's own sigma and its share of ``delta_hat``."""
        modes = list(modes)
        if self._fast is not None:
            return self._solve_compiled(ctx, modes, delta_hat, magnitudes)
        out = {}
        pred = predict_free(ctx.model, ctx.xi0, self.config.mpc.horizon, self.S)
        for i, n in enumerate(modes):
            mag = None if magnitudes is None else (magnitudes[0][i], magnitudes[1][i])
            d = self.design(n, ctx.v, ctx.mu, None if mag is None else mag[0])
            out[n] = self.controllers[n].solve(ctx.model, d, ctx.xi0, ctx.ref, ctx.xi_ref,
                                               ctx.steer_now, delta_hat, pred, mag,
                                               None if ctx.lims is None else ctx.lims * self.scaling.x_scale,
                                               round(ctx.mu, 3), ctx.umax)
        return out

    def _solve_compiled(self, ctx: StepContext, modes: list[int], delta_hat, magnitudes) -> Mapping[int, MPCResult]:
        """All modes' QPs in one compiled call; DAQP only where a constraint is active."""
        cfg = self.config.mpc
        if not modes:
            return {}
        v_key = (tuple(modes), self.grid_speed(ctx.v), round(ctx.mu, 3))
        stack = self._fast_stack.get(v_key)
        if stack is None:
            SIG = np.array([self.controllers[n].problem.sigma for n in modes])
            MASK = np.array([self.controllers[n].problem.offset_mask for n in modes], dtype=bool)
            PP = np.array([self.design(n, ctx.v, ctx.mu).P for n in modes])
            QW = self._weights(SIG, ctx.mu)
            stack = self._fast_stack[v_key] = (SIG, MASK, PP, QW)
        SIG, MASK, PP, QW = stack
        if magnitudes is None:
            DH = np.where(MASK, np.asarray(delta_hat, dtype=float)[None, :], 0.0)
        else:
            DH = np.ascontiguousarray(magnitudes[1], dtype=float)
            mag = np.ascontiguousarray(magnitudes[0], dtype=float)
            # the sigmas, designs and weights for these estimated sigmas: the same as the sample
            # before's most of the time (a dict lookup), else made below and remembered
            r_key = (v_key, mag.tobytes())
            hit = self._raw_cache.get(r_key)
            if hit is not None:
                SIG, PP, QW = hit
                return self._solve_stack(ctx, modes, SIG, DH, PP, QW)
            sig_in = np.maximum(mag, cfg.min_sigma)
            other = (sig_in != SIG).any(axis=1)   # designs the stack does not hold
            if other.any():
                # the stack with those rows' designs (``design``'s, rounded to SIGMA_STEP), cached
                # by the rounded sigmas: a dict lookup per sample, not one per row
                rounded = np.maximum(np.round(sig_in / SIGMA_STEP) * SIGMA_STEP, cfg.min_sigma)
                p_key = (v_key, other.tobytes(), rounded.tobytes())
                got = self._pp_cache.get(p_key)
                if got is None:
                    got = PP.copy()
                    for i in other.nonzero()[0].tolist():
                        got[i] = self.design(modes[i], ctx.v, ctx.mu, sig_in[i].tolist()).P
                    if len(self._pp_cache) >= _PP_CACHE_MAX:
                        self._pp_cache.clear()
                    self._pp_cache[p_key] = got
                PP = got
            SIG = sig_in
            QW = self._weights(SIG, ctx.mu)
            if len(self._raw_cache) >= _RAW_CACHE_MAX:
                self._raw_cache.clear()
            self._raw_cache[r_key] = (SIG, PP, QW)
        return self._solve_stack(ctx, modes, SIG, DH, PP, QW)

    def _solve_stack(self, ctx: StepContext, modes: list[int], SIG, DH, PP, QW) -> Mapping[int, MPCResult]:
        """The modes' QPs for these sigmas, offsets, terminal weights and tracking weights (M rows
        each): the Riccati kernel, or the condensed QPs (DAQP where a constraint is active)."""
        if self._ric is not None:
            return self._solve_riccati(ctx, modes, SIG, DH, PP, QW)
        ws = self._condensed(ctx, SIG, DH, PP, QW)
        self._last_feas = ws.FEAS
        su = self.shared.u_scale
        U = (ws.ZU[:, :6] * su).clip(ws.LO, ws.HI)
        out = {}
        for i, n in enumerate(modes):
            if ws.FEAS[i]:
                out[n] = MPCResult(u=U[i], status=STATUS_OK, slack=0.0, iterations=0)
            else:
                out[n] = self._daqp(ws, i, n)
        return out

    def _weights(self, SIG, mu: float = 1.0) -> np.ndarray:
        """(M, 8) each design's tracking weights (``MPCConfig.weights_all``), cached by which rows
        have a lost steer (the weights depend on nothing else): a few µs per step, not a numpy
        build of the array."""
        thr, rear = self._lost_sigma, self.vehicle.limits.rear_steer
        mu = round(float(mu), 3)
        key = (mu,) + tuple(f < thr or (rear and r < thr) for f, r in SIG[:, :2].tolist())
        W = self._qw_cache.get(key)
        if W is None:
            W = self._qw_cache[key] = self.config.mpc.weights_all(SIG, rear, mu)
        return W

    def _condensed(self, ctx: StepContext, SIG, DH, PP, QW):
        """Every given mode's condensed QP and its unconstrained optimum, in one compiled call
        (``QW`` (M, 8): each mode's tracking weights, ``MPCConfig.weights``)."""
        cfg = self.config.mpc
        fast = self._fast
        assert fast is not None                 # the compiled path only (solve() checked)
        ws = self._fast_ws.get(len(SIG))
        if ws is None:
            ws = self._fast_ws[len(SIG)] = fast.BankWorkspace(len(SIG), cfg.horizon, cfg.soft_constraints)
        m = ctx.model
        fast.predict_into(m.Phi, m.B_xi, m.g, ctx.xi0, ws.Ew, ws.e0, ws.Tw, ws.t0, self.shared.s_rear)
        fast.assemble_all(ws.pred, self.qp_sample(ctx), self.shared, QPModes(SIG, DH, PP, QW), ws.out)
        return ws

    def qp_sample(self, ctx: StepContext) -> QPSample:
        """This sample's data of every mode's QP (``control/problem.py``), as the kernels take it."""
        m = ctx.model
        return QPSample(m.Phi, m.B_xi, m.g, ctx.xi0, ctx.ref, ctx.xi_ref, ctx.steer_now, self._umax12(ctx),
                        self._lims8(ctx))

    def _umax12(self, ctx: StepContext) -> np.ndarray:
        """(12) the limits on the commands and on what is delivered at this sample (the tyres' torque
        bound), or the actuators' own on both."""
        return np.r_[self._umax, self._umax] if ctx.umax is None else ctx.umax

    def _lims8(self, ctx: StepContext) -> np.ndarray:
        """The scaled soft limits of this sample (the envelope's), or the static ones."""
        if ctx.lims is not None:
            return ctx.lims
        return self.envelope_limits(ctx.v, ctx.mu)

    def _daqp(self, ws, i: int, n: int) -> MPCResult:
        """Mode n's condensed QP (row i of the workspace) by its DAQP workspace, warm from the last
        active set it solved; a failed solve gives the unconstrained optimum clipped, counted."""
        su, n_u = self.shared.u_scale, ws.n_u
        z, status, iters = self.controllers[n].solve_qp(ws.H[i], ws.F[i], ws.A[i], ws.BHI[i], ws.BLO[i])
        if status != STATUS_OK:
            z = np.concatenate([np.clip(ws.ZU[i], ws.BLO[i, :n_u], ws.BHI[i, :n_u]), np.zeros(ws.n - n_u)])
        slack = float(np.max(z[n_u:ws.n])) if ws.n > n_u else 0.0
        return MPCResult(u=np.clip(z[:6] * su, ws.LO[i], ws.HI[i]), status=status,
                         slack=max(slack, 0.0), iterations=iters)

    def _solve_riccati(self, ctx: StepContext, modes: list[int], SIG, DH, PP, QW) -> Solutions:
        """Every mode's unconstrained optimum by the Riccati recursion in one compiled call; where it
        violates a constraint, the dual active-set method on the same factors; where that does not
        finish (it reports why), the condensed QP and DAQP."""
        cfg = self.config.mpc
        ric = self._ric
        assert ric is not None                  # the compiled riccati path only (_solve_compiled checked)
        rws = self._ric_ws.get(len(modes))
        if rws is None:
            rws = self._ric_ws[len(modes)] = ric.RiccatiWorkspace(len(modes), cfg.horizon)
        shared = self.shared
        soft = shared.soft
        sample = self.qp_sample(ctx)
        lims = sample.lims
        self.envelope_handovers = 0
        rws.unconstrained(sample, shared, QPModes(SIG, DH, PP, QW))
        # the envelope's beta and gamma rows, which the active set does not hold: a mode whose
        # optimum leaves them (rws.BODY) goes to the condensed QP (the same problem, every row)
        body = rws.BODY
        feas_all = rws.FEAS & ~body
        self._last_feas = feas_all
        su = shared.u_scale
        U = rws.U0.copy()
        M = len(modes)
        if feas_all.all():
            zi, zf = self._zeros(M)
            return Solutions(modes, U, zi, zf, zi, Status.OK)
        status_all, slack_all, iters_all = np.zeros(M, dtype=np.int64), np.zeros(M), np.zeros(M, dtype=np.int64)
        out = Solutions(modes, U, status_all, slack_all, iters_all)
        for i, (n, feasible, leaves) in enumerate(zip(modes, feas_all.tolist(), body.tolist())):
            if feasible:
                continue
            if leaves:
                status = 1
                self.envelope_handovers += 1
            else:
                status, iters = rws.active_set(i, shared, self._warm.get(n) if self.warm_start else None)
                if status == 0 and soft and (np.abs(rws.body_outputs(i)) > lims[:2] + 1e-9).any():
                    status = 1
                    self.envelope_handovers += 1
            if status == 0:
                if self.warm_start:
                    self._warm[n] = rws.active()
                slack = float(rws.S.max()) if soft else 0.0
                r = MPCResult(u=(rws.U[0] * su).clip(rws.LO[i], rws.HI[i]), status=STATUS_OK,
                              slack=max(slack, 0.0), iterations=iters)
            else:
                ws = self._condensed(ctx, SIG[i:i + 1], DH[i:i + 1], PP[i:i + 1], QW[i:i + 1])
                r = self._daqp(ws, 0, n)
            U[i] = r.u
            status_all[i], slack_all[i], iters_all[i] = r.status, r.slack, r.iterations
        return out

    def _zeros(self, M: int) -> tuple[np.ndarray, np.ndarray]:
        """Read-only zeros (M) of int and float: the status, slack and iterations of a solve in which
        every mode's optimum was feasible."""
        z = self._zeros_cache.get(M)
        if z is None:
            zi, zf = np.zeros(M, dtype=np.int64), np.zeros(M)
            zi.flags.writeable = zf.flags.writeable = False
            z = self._zeros_cache[M] = (zi, zf)
        return z

    @property
    def binding(self) -> np.ndarray | None:
        """After a compiled solve: per mode asked for (in order), whether its unconstrained optimum
        violated a constraint, so that an active-set solve ran (None before, or on the reference path)."""
        return None if self._last_feas is None else ~self._last_feas

    def reset(self) -> None:
        for c in self.controllers.values():
            c.reset()
        self._warm.clear()
