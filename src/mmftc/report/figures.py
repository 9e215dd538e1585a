"""Figures of one run, from its trajectory record only (never from live objects)."""

from __future__ import annotations

import os
from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402

from mmftc.faults import MODES  # noqa: E402
from mmftc.params import WHEELS  # noqa: E402
from mmftc.sim.trajectory import Trajectory  # noqa: E402


def _switches(ax, traj: Trajectory) -> None:
    for ts in traj.meta.get("mode_switch_times", []) or []:
        ax.axvline(ts, color="0.6", lw=0.8, ls=":")


def _band(ax, limit: float | None) -> None:
    if limit:
        ax.axhspan(-limit, limit, color="tab:green", alpha=0.07, lw=0)
        for s in (-1, 1):
            ax.axhline(s * limit, color="tab:green", lw=0.8, ls="--")


def _slip_angles(ax, traj: Trajectory, x) -> None:
    ax.plot(x, traj["alpha_f"], label=r"$\alpha_f$")
    ax.plot(x, traj["alpha_fr"], "--", lw=1, label=r"$\alpha_{fr}$")
    ax.plot(x, traj["alpha_r"], label=r"$\alpha_r$")
    ax.plot(x, traj["alpha_rr"], "--", lw=1, label=r"$\alpha_{rr}$")
    _band(ax, traj.meta.get("slip_angle_front_limit"))
    ax.set_ylabel("slip angle (rad)")
    ax.legend(loc="best", fontsize=8, ncol=2)


def _slip_ratios(ax, traj: Trajectory, x) -> None:
    for w in WHEELS:
        ax.plot(x, traj[f"kappa_{w}"], label=rf"$\kappa_{{{w}}}$")
    _band(ax, traj.meta.get("slip_ratio_limit"))
    ax.set_ylabel("slip ratio (-)")
    ax.legend(loc="best", fontsize=8, ncol=2)


def _torques(ax, traj: Trajectory, x, prefix: str, what: str) -> None:
    for w in WHEELS:
        ax.plot(x, traj[f"{prefix}T_{w}"], label=f"$T_{{{w}}}$")
    _band(ax, traj.meta.get("torque_max"))
    ax.set_ylabel(f"wheel torque, {what} (N·m)")
    ax.legend(loc="best", fontsize=8, ncol=2)


def _steer(ax, traj: Trajectory, x, prefix: str, what: str) -> None:
    ax.plot(x, np.degrees(traj[f"{prefix}delta_f"]), label=r"$\delta_f$")
    ax.plot(x, np.degrees(traj[f"{prefix}delta_r"]), label=r"$\delta_r$")
    ax.plot(x, np.degrees(traj["delta_driver"]), "k--", lw=1, label="driver")
    ax.set_ylabel(f"road-wheel steer, {what} (deg)")
    ax.legend(loc="best", fontsize=8)


def _save(fig, path: Path, dpi: int) -> Path:
    tmp = path.with_name(path.stem + ".tmp" + path.suffix)
    fig.savefig(tmp, dpi=dpi)
    plt.close(fig)
    os.replace(tmp, path)
    return path


def plot_run(traj: Trajectory, path: str | os.PathLike, title: str | None = None) -> Path:
    """A 3x2 panel of the run: yaw rate, sideslip, slip angles, slip ratios, torques, steer."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    t = traj["t"]
    m = traj.meta
    fig, axs = plt.subplots(3, 2, figsize=(11, 8.5), sharex=True)
    # a fixed layout: constrained_layout costs ~0.4 s a figure, a third of a warm `mmftc run`
    fig.subplots_adjust(left=0.075, right=0.985, bottom=0.065, top=0.935, wspace=0.2, hspace=0.1)

    ax = axs[0, 0]
    ax.plot(t, traj["gamma"], label=r"$\gamma$")
    ax.plot(t, traj["gamma_r"], "k--", lw=1, label=r"$\gamma_r$")
    ax.set_ylabel("yaw rate (rad/s)")
    ax.legend(loc="best", fontsize=8)

    ax = axs[0, 1]
    ax.plot(t, traj["beta"], label=r"$\beta$")
    ax.plot(t, traj["beta_r"], "k--", lw=1, label=r"$\beta_r$")
    _band(ax, m.get("sideslip_limit"))
    ax.set_ylabel("sideslip (rad)")
    ax.legend(loc="best", fontsize=8)

    _slip_angles(axs[1, 0], traj, t)
    _slip_ratios(axs[1, 1], traj, t)
    _torques(axs[2, 0], traj, t, "act_", "applied")
    _steer(axs[2, 1], traj, t, "act_", "applied")
    for a in axs[2]:
        a.set_xlabel("time (s)")

    for a in axs.flat:
        _switches(a, traj)
        a.grid(alpha=0.3)
    fig.suptitle(title or f"{m.get('scenario', '')} — {m.get('controller', '')}")
    return _save(fig, path, 110)


def plot_path(traj: Trajectory, path_obj, body, out: str | os.PathLike, title: str | None = None) -> Path:
    """The ground track of a path-following run: the driver's path, the CG's track, the body's
    outline every half second and, on the ISO 3888-2 track, the cone lines of its lanes."""
    out = Path(out)
    out.parent.mkdir(parents=True, exist_ok=True)
    X, Y, psi, t = traj["X"], traj["Y"], traj["psi"], traj["t"]
    fig, ax = plt.subplots(figsize=(11, 4.2), constrained_layout=True)
    sel = (path_obj.x >= X.min() - 5) & (path_obj.x <= X.max() + 5)
    ax.plot(path_obj.x[sel], path_obj.y[sel], "k--", lw=1, label="driver's path")
    ax.plot(X, Y, lw=1.5, label="CG")
    fwd, back, half = body.lf + body.overhang_front, body.lr + body.overhang_rear, body.width / 2
    for k in range(0, len(t), max(1, int(round(0.5 / max(t[1] - t[0], 1e-9))) if len(t) > 1 else 1)):
        c, s_ = np.cos(psi[k]), np.sin(psi[k])
        corners = [(a, b) for a, b in ((fwd, half), (fwd, -half), (-back, -half), (-back, half), (fwd, half))]
        ax.plot([X[k] + a * c - b * s_ for a, b in corners], [Y[k] + a * s_ + b * c for a, b in corners],
                color="tab:blue", lw=0.6, alpha=0.6)
    for g in path_obj.gates:
        for y in (g.y_low, g.y_high):
            ax.plot([g.x0, g.x1], [y, y], color="tab:red", lw=2)
            ax.plot([g.x0, g.x1], [y, y], "o", color="tab:orange", ms=5)
    ax.set_xlabel("X (m)")
    ax.set_ylabel("Y (m; lateral scale exaggerated)")
    ax.grid(alpha=0.3)
    ax.legend(loc="best", fontsize=8)
    m = traj.meta
    ax.set_title(title or f"{m.get('scenario', '')} — {m.get('controller', '')}")
    return _save(fig, out, 110)


MODE_COLOURS = ("tab:blue", "tab:orange", "tab:green", "tab:red", "tab:purple", "tab:brown", "tab:pink", "tab:gray")


def plot_paper(traj: Trajectory, path: str | os.PathLike, title: str | None = None) -> Path:
    """A figure like the paper's Figs. 7-10, from the record only: lambda_t with the true mode,
    gamma and its reference, the slip angles and theirs, the four slip ratios, the four wheel
    torques and the two steer angles, with the stable ranges drawn."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    k = traj["k"]
    m = traj.meta
    fig, axs = plt.subplots(3, 2, figsize=(12, 9), sharex=True, constrained_layout=True)

    ax = axs[0, 0]
    if "lambda_1" in traj:
        for c, i in enumerate(MODES):
            ax.plot(k, traj[f"lambda_{i}"], color=MODE_COLOURS[c], lw=1.2, label=f"$\\lambda_{i}$")
        ax.set_ylim(-0.05, 1.05)
        ax.set_ylabel(r"weights $\lambda_t$")
        tm = traj["true_mode"].astype(int)
        for c, i in enumerate(MODES):   # the true mode as a band at the top
            sel = tm == i
            if sel.any():
                ax.fill_between(k, 1.0, 1.05, where=sel, color=MODE_COLOURS[c], step="mid", lw=0)
        ax.legend(loc="center left", fontsize=7, ncol=2, title="band: true mode", title_fontsize=7)
    else:
        ax.step(k, traj["true_mode"], where="post", color="k")
        ax.set_ylabel("true mode (no recognizer)")
        ax.set_ylim(0.5, 8.5)

    ax = axs[0, 1]
    ax.plot(k, traj["gamma"], label=r"$\gamma$")
    ax.plot(k, traj["gamma_r"], "k--", lw=1, label=r"$\gamma_r$")
    ax.set_ylabel("yaw rate (rad/s)")
    ax.legend(loc="best", fontsize=8)

    _slip_angles(axs[1, 0], traj, k)
    _slip_ratios(axs[1, 1], traj, k)
    _torques(axs[2, 0], traj, k, "u_", "commanded")
    _steer(axs[2, 1], traj, k, "u_", "commanded")
    for a in axs[2]:
        a.set_xlabel("sampling point k")

    Ts = float(m.get("Ts", 0.05))
    for a in axs.flat:
        for ts in m.get("mode_switch_times", []) or []:
            a.axvline(ts / Ts, color="0.6", lw=0.8, ls=":")
        a.grid(alpha=0.3)
    fig.suptitle(title or f"{m.get('scenario', '')} — {m.get('controller', '')}")
    return _save(fig, path, 100)
