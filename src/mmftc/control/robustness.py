"""The robustness check of Section 3.3, per mode.

For each mode's design (the LQR of the bank at one speed and road friction):

* the Riccati solution phi (eq. 25, discrete) is positive definite on the
  controllable subspace (the model's two redundant slip-angle directions are
  invariants no controller can move; every vehicle state has them zero);
* the discrete closed loop ``Phi - B sigma K`` has spectral radius below 1;
* the Lyapunov function V = x' phi x decreases along the closed loop
  (eq. 26, discrete form): ``A_cl' phi A_cl - phi`` is negative definite.

A numerical caveat, reported rather than hidden: the wheel-slip modes decay by
about e^{-300 Ts} = 3e-7 within one period, so the cost-to-go of a slip-ratio
deviation is ~1e-13 of the largest and phi's smallest eigenvalues sit at the
level of double-precision round-off (positive in exact arithmetic).  ``robust``
therefore asks for phi >= 0 and a Lyapunov decrease to within ``RELATIVE_TOL`` of
phi's largest eigenvalue, and for the spectral radius below 1, which is what
guarantees the decrease.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from mmftc.control.bank import BankConfig, ControllerBank
from mmftc.params import Vehicle


RELATIVE_TOL = 1e-10


@dataclass(frozen=True)
class ModeRobustness:
    mode: int
    speed: float
    mu: float
    phi_min_eigenvalue: float
    phi_max_eigenvalue: float
    spectral_radius: float
    lyapunov_max_eigenvalue: float
    """Largest eigenvalue of A_cl' phi A_cl - phi (negative: V decreases)."""

    @property
    def robust(self) -> bool:
        tol = RELATIVE_TOL * self.phi_max_eigenvalue
        return (self.phi_max_eigenvalue > 0 and self.phi_min_eigenvalue >= -tol
                and self.lyapunov_max_eigenvalue <= tol and self.spectral_radius < 1)


def robustness_report(vehicle: Vehicle, Ts: float = 0.05, speeds=(20.0,), mu: float | None = None,
                      config: BankConfig | None = None) -> list[ModeRobustness]:
    bank = ControllerBank(vehicle, Ts, config)
    mu = vehicle.tyre.mu if mu is None else mu
    out = []
    for v in speeds:
        for mode in bank.modes:
            d = bank.design(mode, v, mu)
            Pr, Acl = d.P_reduced, d.A_cl_reduced
            lyap = Acl.T @ Pr @ Acl - Pr
            eig = np.linalg.eigvalsh(0.5 * (Pr + Pr.T))
            out.append(ModeRobustness(
                mode=mode, speed=float(v), mu=float(mu),
                phi_min_eigenvalue=float(eig.min()), phi_max_eigenvalue=float(eig.max()),
                spectral_radius=float(np.abs(np.linalg.eigvals(Acl)).max()),
                lyapunov_max_eigenvalue=float(np.linalg.eigvalsh(0.5 * (lyap + lyap.T)).max()),
            ))
    return out
