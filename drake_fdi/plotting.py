"""Figures of a :class:`~drake_fdi.scenario.SimulationResult` (the paper's Figs. 1–3)."""

from __future__ import annotations

from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402

_JOINT_COLORS = ("tab:blue", "tab:orange", "tab:green", "tab:red", "tab:purple")


def _onsets(result) -> list[float]:
    return sorted({f["start"] for f in result.metadata.get("faults", [])})


def _mark_onsets(ax, result):
    for t in _onsets(result):
        ax.axvline(t, color="0.4", ls=":", lw=1)


def _color(j):
    return _JOINT_COLORS[j % len(_JOINT_COLORS)]


def _finish(fig, axes, result, path, title, *, legend_loc, ncol=1):
    """Onset marks, grids, legends and title; saves (and closes) the figure if ``path``."""
    for ax in axes:
        _mark_onsets(ax, result)
        ax.grid(alpha=0.3)
        ax.legend(loc=legend_loc, fontsize=8, ncol=ncol)
    axes[0].set_title(title)
    fig.tight_layout()
    if path is not None:
        fig.savefig(Path(path), dpi=110)
        plt.close(fig)
    return fig


def plot_joints(result, path=None, *, title: str | None = None):
    """Joint positions, velocities and tracking error (the paper's Fig. 1).

    Returns the Figure; also saves it as PNG when ``path`` is given.
    """
    t = result.time
    q, v = result["q"], result["v"]
    qd, vd = result["q_desired"], result["v_desired"]
    fig, axes = plt.subplots(3, 1, figsize=(8, 7.5), sharex=True)
    for j in range(q.shape[1]):
        c = _color(j)
        axes[0].plot(t, q[:, j], color=c, label=f"$q_{j + 1}$")
        axes[0].plot(t, qd[:, j], color=c, ls="--", lw=1, label=f"$q_{{d,{j + 1}}}$")
        axes[1].plot(t, v[:, j], color=c, label=f"$\\dot q_{j + 1}$")
        axes[1].plot(t, vd[:, j], color=c, ls="--", lw=1)
        axes[2].plot(t, 1e3 * (qd[:, j] - q[:, j]), color=c, label=f"$e_{j + 1}$")
    axes[0].set_ylabel("position (rad)")
    axes[1].set_ylabel("velocity (rad/s)")
    axes[2].set_ylabel("tracking error (mrad)")
    axes[2].set_xlabel("time (s)")
    title = title or "Joint motion (dotted: fault onset)"
    return _finish(fig, axes, result, path, title, legend_loc="upper right", ncol=4)


def plot_residual(result, path=None, *, title: str | None = None):
    """Tracking error, energy residual r_E with threshold ±th, and the detection
    instant (the paper's Figs. 2–3). Returns the Figure; saves a PNG if ``path``."""
    t = result.time
    fig, axes = plt.subplots(2, 1, figsize=(8, 6), sharex=True)
    e = result["q_desired"] - result["q"]
    for j in range(e.shape[1]):
        axes[0].plot(t, 1e3 * e[:, j], color=_color(j), label=f"$e_{j + 1}$")
    axes[0].set_ylabel("tracking error (mrad)")
    r = result["residual"][:, 0]
    axes[1].plot(t, r, color="k", lw=1.2, label="$r_E$ (16)")
    if "threshold" in result:
        th = result["threshold"][:, 0]
        axes[1].fill_between(t, -th, th, color="tab:green", alpha=0.2, label="$\\pm th$")
    if "detection_time" in result:
        td = result["detection_time"][-1, 0]
        if np.isfinite(td):
            for ax in axes:
                ax.axvline(td, color="tab:red", lw=1.2)
            axes[1].annotate(
                f"detected {td:.3f} s",
                (td, 0),
                xytext=(5, 20),
                textcoords="offset points",
                color="tab:red",
            )
    axes[1].set_ylabel("energy (J)")
    axes[1].set_xlabel("time (s)")
    title = title or "Energy residual and threshold (dotted: fault onset)"
    return _finish(fig, axes, result, path, title, legend_loc="upper left")


def plot_isolation(result, patterns, path=None, *, title: str | None = None):
    """Residual evolution vs identified pattern energies, and final σ as bars.

    ``patterns`` is the :class:`~drake_fdi.isolation.FaultPatterns` the isolator used.
    The pattern energies are recomputed from the logs with the same kernel
    (:meth:`FaultPatterns.energies`). Returns the Figure; saves a PNG if ``path``.
    """
    t = result.time
    t_f = result["detection_time"][-1, 0]
    fig, (ax, bars) = plt.subplots(1, 2, figsize=(11, 4.2), gridspec_kw={"width_ratios": [2, 1]})
    labels = patterns.labels
    sigma = result["correlation"][-1]
    isolated = result["isolated"][-1] > 0.5
    magnitude = result["magnitude"][-1]
    if np.isfinite(t_f):
        after = t >= t_f
        w = result["fault_energy"][:, 0]
        w_f = np.interp(t_f, t, w)
        ax.plot(t[after], w[after] - w_f, color="k", lw=2, label="$W(t) - W(t_F)$")
        x = np.hstack([result["q"], result["v"]])
        e = patterns.energies(t, x, result["torque_commanded"], t_start=t_f)
        total = np.zeros(after.sum())
        for j, label in enumerate(labels):
            if isolated[j]:
                part = magnitude[j] * e[after, j]
                total += part
                ax.plot(
                    t[after],
                    part,
                    lw=1.2,
                    ls="--",
                    label=f"$K$ e [{label}], K = {magnitude[j]:.4g}",
                )
        if isolated.sum() > 1:
            ax.plot(t[after], total, color="tab:red", lw=1, ls=":", label="sum of patterns")
        ax.axvline(t_f, color="tab:red", lw=1)
    ax.set_xlabel("time (s)")
    ax.set_ylabel("energy since detection (J)")
    ax.grid(alpha=0.3)
    ax.legend(fontsize=8, loc="best")
    colors = ["tab:red" if i else "0.6" for i in isolated]
    bars.bar(labels, sigma, color=colors)
    bars.axhline(0, color="k", lw=0.8)
    bars.set_ylim(-1, 1.05)
    bars.set_ylabel("correlation σ (eq. 23)")
    bars.set_title("red: isolated", fontsize=9)
    bars.grid(alpha=0.3, axis="y")
    fig.suptitle(title or "Fault isolation")
    fig.tight_layout()
    if path is not None:
        fig.savefig(Path(path), dpi=110)
        plt.close(fig)
    return fig
