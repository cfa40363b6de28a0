"""Figures of a run, from its ``timeseries.npz`` (matplotlib, the ``plots`` extra).

The set a reader of the paper expects (theory 9.2): 3-D trajectories, formation error on a
log axis, attitude against command, inputs, disturbance against estimate (outer and inner,
50 ms running means) and the adaptive parameters.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from gcs_tools.sim.metrics import running_mean
from heliform.protocol import Mode

__all__ = ["plot_mission", "plot_run"]

AXES = ("x", "y", "z")
ANGLES = ("phi", "theta", "psi")


def _figures(out_dir: Path, title: str, written: list[Path]):
    """matplotlib's pyplot (Agg) and a ``save(fig, name)`` that writes ``out_dir/name.png``."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    def save(fig, name: str) -> None:
        fig.suptitle(f"{title}: {name.replace('_', ' ')}")
        fig.tight_layout()
        path = out_dir / f"{name}.png"
        fig.savefig(path, dpi=90)
        plt.close(fig)
        written.append(path)

    return plt, save


def plot_run(npz_path: Path, out_dir: Path, title: str) -> list[Path]:
    """Write the PNG figures of a run; return their paths.

    Raises
    ------
    ImportError
        When matplotlib is not installed.
    """
    written: list[Path] = []
    plt, save = _figures(out_dir, title, written)
    d = np.load(npz_path)
    t = d["t"]
    n = d["p_ned"].shape[1]

    fig = plt.figure(figsize=(7, 6))
    ax = fig.add_subplot(projection="3d")
    ax.plot(d["leader"][:, 1], d["leader"][:, 0], -d["leader"][:, 2], "k--", label="leader")
    for i in range(n):
        p = d["p_ned"][:, i]
        ax.plot(p[:, 1], p[:, 0], -p[:, 2], label=f"follower {i + 1}")
    ax.set_xlabel("east (m)")
    ax.set_ylabel("north (m)")
    ax.set_zlabel("altitude (m)")
    ax.legend(fontsize=7)
    save(fig, "trajectories_3d")

    fig, ax = plt.subplots(figsize=(8, 4))
    for i in range(n):
        ax.semilogy(t, np.maximum(d["formation_error"][:, i], 1e-9), label=f"follower {i + 1}")
    ax.axhline(0.1, color="grey", lw=0.5)
    ax.axhline(0.02, color="grey", lw=0.5)
    ax.set_xlabel("t (s)")
    ax.set_ylabel("|p_i - delta_i - p_0| (m)")
    ax.legend(fontsize=7)
    ax.grid(True, which="both", alpha=0.3)
    save(fig, "formation_error")

    fig, axes = plt.subplots(3, 1, figsize=(8, 7), sharex=True)
    for k in range(3):
        axes[k].plot(t, d["euler"][:, 0, k], label="attitude (follower 1)")
        if "theta_d" in d:  # a SITL record has the states, not the controllers' commands
            axes[k].plot(t, d["theta_d"][:, 0, k], "--", label="command")
        axes[k].set_ylabel(f"{ANGLES[k]} (rad)")
    axes[0].legend(fontsize=7)
    axes[-1].set_xlabel("t (s)")
    save(fig, "attitude_tracking" if "theta_d" in d else "attitude")

    fig, axes = plt.subplots(4, 1, figsize=(8, 8), sharex=True)
    for j, label in enumerate(("T_M (N)", "T_T (N)", "a (rad)", "b (rad)")):
        for i in range(n):
            axes[j].plot(t, d["u"][:, i, j], lw=0.7)
        axes[j].set_ylabel(label)
    axes[-1].set_xlabel("t (s)")
    save(fig, "inputs")

    if "outer_d_hat" in d:
        _plot_observers(plt, save, d, t, n)
    return written


def _plot_observers(plt, save, d, t: np.ndarray, n: int) -> None:
    """The observers' figures of an in-process run: disturbance against estimate (outer and inner,
    50 ms running means) and the adaptive parameters; ``d`` is the loaded ``timeseries.npz``."""
    for loop, tt, window_s in (("outer", t, 0.05), ("inner", d["t_inner"], 0.05)):
        period = float(tt[1] - tt[0])
        w = max(1, round(window_s / period))
        est = running_mean(d[f"{loop}_d_hat"], w)
        true = running_mean(d[f"{loop}_d_true"], w)
        fig, axes = plt.subplots(3, 1, figsize=(8, 7), sharex=True)
        for k in range(3):
            axes[k].plot(tt, true[:, 0, k], label="true (follower 1)")
            axes[k].plot(tt, est[:, 0, k], "--", label="estimate")
            axes[k].set_ylabel(AXES[k] if loop == "outer" else ANGLES[k])
        axes[0].legend(fontsize=7)
        axes[-1].set_xlabel("t (s), 50 ms running means")
        save(fig, f"disturbance_{loop}")
    fig, axes = plt.subplots(2, 1, figsize=(8, 5), sharex=True)
    for i in range(n):
        axes[0].plot(t, d["outer_w_norm"][:, i], label=f"outer {i + 1}")
        axes[0].plot(t, d["inner_w_norm"][:, i], "--", label=f"inner {i + 1}")
        axes[1].plot(t, d["outer_rho"][:, i])
        axes[1].plot(t, d["inner_rho"][:, i], "--")
    axes[0].set_ylabel("|W_hat|_F")
    axes[1].set_ylabel("rho_hat")
    axes[0].legend(fontsize=6, ncol=2)
    axes[-1].set_xlabel("t (s)")
    save(fig, "adaptive_parameters")


def plot_mission(npz_path: Path, steps: list[dict], out_dir: Path, title: str) -> list[Path]:
    """The figures of a mission run (:mod:`gcs_tools.missions.flight`): a top-down map (north up,
    metres) of the true tracks and the leader's, the altitudes, and each follower's formation error
    from its telemetry (log axis), with the steps' start times marked; return their paths.

    Raises
    ------
    ImportError
        When matplotlib is not installed.
    """
    written: list[Path] = []
    plt, save = _figures(out_dir, title, written)
    d = np.load(npz_path)
    leader = d["leader_track"]
    ids = [int(s) for s in d["system_ids"]] if "system_ids" in d else []

    fig, ax = plt.subplots(figsize=(7, 7))
    if len(leader):
        ax.plot(leader[:, 2], leader[:, 1], "k--", lw=1, label="leader")
    if "p_ned" in d:
        for i, sysid in enumerate(ids):
            p = d["p_ned"][:, i]
            if not len(p):  # the world recorded no sample: an empty map, not an IndexError
                continue
            line, = ax.plot(p[:, 1], p[:, 0], lw=1, label=f"follower {sysid}")
            ax.plot(p[0, 1], p[0, 0], "o", color=line.get_color(), ms=4)
            ax.plot(p[-1, 1], p[-1, 0], "s", color=line.get_color(), ms=4)
    ax.set_aspect("equal", adjustable="datalim")
    ax.set_xlabel("east (m)")
    ax.set_ylabel("north (m)")
    ax.grid(True, alpha=0.3)
    _legend(ax)
    save(fig, "map")

    fig, ax = plt.subplots(figsize=(8, 3.5))
    if "p_ned" in d:
        for i, sysid in enumerate(ids):
            ax.plot(d["t"], -d["p_ned"][:, i, 2], lw=1, label=f"follower {sysid}")
    if len(leader):
        ax.plot(leader[:, 0], -leader[:, 3], "k--", lw=1, label="leader")
    ax.set_xlabel("t (s, simulated)")
    ax.set_ylabel("altitude (m)")
    ax.grid(True, alpha=0.3)
    _legend(ax)
    save(fig, "altitude")

    fig, ax = plt.subplots(figsize=(8, 4))
    for key in sorted(k for k in d.files if k.startswith("formation_")):
        rows = d[key]
        if len(rows):
            fly = rows[:, 2] == int(Mode.FORMATION)
            err = np.where(fly, rows[:, 1], np.nan)
            ax.semilogy(rows[:, 0], np.maximum(err, 1e-4), lw=1, label=f"follower {key.split('_')[1]}")
    labelled = -np.inf
    for step in steps:  # mark the steps that move the fleet; label those at least 2 s apart
        action = step["step"].split()[0]
        if action in ("param", "arm", "disarm", "wait"):
            continue
        ax.axvline(step["t_start_s"], color="grey", lw=0.5, alpha=0.6)
        if step["t_start_s"] - labelled >= 2.0:
            labelled = step["t_start_s"]
            ax.text(step["t_start_s"], 1.02, action, rotation=90, fontsize=6, va="bottom",
                    transform=ax.get_xaxis_transform())
    ax.set_xlabel("t (s, simulated)")
    ax.set_ylabel("formation error (m), in FORMATION")
    ax.grid(True, which="both", alpha=0.3)
    _legend(ax)
    save(fig, "formation_error")
    return written


def _legend(ax) -> None:
    """A legend when something was drawn (an empty record draws empty axes, without a warning)."""
    if ax.get_legend_handles_labels()[0]:
        ax.legend(fontsize=7)
