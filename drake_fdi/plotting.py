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
    for ax in axes:
        _mark_onsets(ax, result)
        ax.grid(alpha=0.3)
        ax.legend(loc="upper right", fontsize=8, ncol=4)
    axes[0].set_title(title or "Joint motion (dotted: fault onset)")
    fig.tight_layout()
    if path is not None:
        fig.savefig(Path(path), dpi=110)
        plt.close(fig)
    return fig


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
    for ax in axes:
        _mark_onsets(ax, result)
        ax.grid(alpha=0.3)
        ax.legend(loc="upper left", fontsize=8)
    axes[0].set_title(title or "Energy residual and threshold (dotted: fault onset)")
    fig.tight_layout()
    if path is not None:
        fig.savefig(Path(path), dpi=110)
        plt.close(fig)
    return fig
