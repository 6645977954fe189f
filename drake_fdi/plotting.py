"""Figures of a :class:`~drake_fdi.results.SimulationResult` (the paper's Figs. 1–3).

Figures are ``matplotlib.figure.Figure`` objects made without pyplot: this module never
selects a matplotlib backend or touches pyplot's global state (the command line writes
PNG files; in a notebook the returned Figure displays itself). Labels use the names the
plant gives its joints (stored in the result's metadata).
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
from matplotlib.figure import Figure

from drake_fdi.diagnosis import Status
from drake_fdi.faults import describe_pattern

__all__ = [
    "plot_confusion",
    "plot_delays",
    "plot_identification",
    "plot_isolation",
    "plot_observer",
    "plot_joints",
    "plot_residual",
    "plot_roc",
]

_COLORS = (
    "tab:blue",
    "tab:orange",
    "tab:green",
    "tab:red",
    "tab:purple",
    "tab:brown",
    "tab:pink",
    "tab:gray",
    "tab:olive",
    "tab:cyan",
)


def _color(j):
    return _COLORS[j % len(_COLORS)]


def _names(result, key, n, fallback):
    names = list(result.metadata.get(key, []))
    return names if len(names) == n else [f"{fallback}{j + 1}" for j in range(n)]


def _onsets(result) -> list[float]:
    return sorted({f["start"] for f in result.metadata.get("faults", [])})


def _detection_time(result):
    """t_F: the logged detection_time signal, else the diagnosis's (None: no detection)."""
    if "detection_time" in result:
        t = float(result["detection_time"][-1, 0])
        return t if np.isfinite(t) else None
    diagnosis = result.diagnosis
    return None if diagnosis is None else diagnosis.detection_time


def _mark_events(ax, result, *, label: bool):
    """Fault onsets (ground truth, dotted grey) and the detection instant (red)."""
    for k, t in enumerate(_onsets(result)):
        ax.axvline(
            t, color="0.35", ls=":", lw=1.2, label="fault onset" if label and k == 0 else None
        )
    t_d = _detection_time(result)
    if t_d is not None:
        ax.axvline(
            t_d, color="tab:red", lw=1.2, label=f"detected at {t_d:.3f} s" if label else None
        )


def _save(fig, path):
    # every figure is laid out by matplotlib's constrained layout (made with
    # layout="constrained"): tight_layout warns on many axes or long legends
    if path is not None:
        fig.savefig(Path(path), dpi=110)
    return fig


def plot_joints(result, path=None, *, title: str | None = None) -> Figure:
    """Joint positions, velocities and tracking error (the paper's Fig. 1).

    The reference q_d is drawn as a wide pale band under the measured q (they differ by
    milliradians). Returns the Figure; also saves it as PNG when ``path`` is given.

    Args:
        result: a :class:`~drake_fdi.results.SimulationResult` of a simulation (it needs
            ``q_desired`` and ``v_desired``).
        path: a PNG file to write, or None.
        title: the figure's title (default: what it shows).
    """
    t = result.time
    q, v = result["q"], result["v"]
    qd, vd = result["q_desired"], result["v_desired"]
    names = _names(result, "position_names", q.shape[1], "q")
    fig = Figure(figsize=(8, 7.5), layout="constrained")
    axes = fig.subplots(3, 1, sharex=True)
    for j, name in enumerate(names):
        c = _color(j)
        axes[0].plot(t, qd[:, j], color=c, lw=5, alpha=0.25, label=f"{name} reference")
        axes[0].plot(t, q[:, j], color=c, lw=1.2, label=name)
        axes[1].plot(t, vd[:, j], color=c, lw=5, alpha=0.25)
        axes[1].plot(t, v[:, j], color=c, lw=1.2, label=name)
        axes[2].plot(t, 1e3 * (qd[:, j] - q[:, j]), color=c, lw=1, label=name)
    axes[0].set_ylabel("position (rad)")
    axes[1].set_ylabel("velocity (rad/s)")
    axes[2].set_ylabel("tracking error q_d − q (mrad)")
    axes[2].set_xlabel("time (s)")
    for k, ax in enumerate(axes):
        _mark_events(ax, result, label=k == 0)
        ax.grid(alpha=0.3)
    axes[0].legend(loc="upper left", fontsize=7, ncol=3, bbox_to_anchor=(0, 1.0))
    axes[0].set_title(title or "Joint motion")
    return _save(fig, path)


def _zoom_window(result, t_d):
    """The time span where the band matters: around the detection (or the whole run)."""
    t = result.time
    if t_d is None:
        return t[0], t[-1]
    onsets = [s for s in _onsets(result) if s <= t_d]
    first = onsets[-1] if onsets else t_d
    delay = max(t_d - first, 0.0)
    return max(t[0], first - max(0.1, delay)), min(t[-1], t_d + max(0.2, 2 * delay))


def plot_residual(result, path=None, *, title: str | None = None) -> Figure:
    """Tracking error, energy residual r_E with its band ±th, and a zoom where the band
    matters (the paper's Figs. 2–3).

    The residual of a clear fault is hundreds of times the band, so the bottom panel
    zooms on the detection: the last stretch before it, with the band at full height.
    Returns the Figure; also saves a PNG if ``path`` is given.

    Args:
        result: a :class:`~drake_fdi.results.SimulationResult` (of a simulation or of
            :func:`~drake_fdi.offline.analyze_log`).
        path: a PNG file to write, or None.
        title: the figure's title (default: what it shows).
    """
    t = result.time
    fig = Figure(figsize=(8, 8), layout="constrained")
    axes = fig.subplots(3, 1)
    if "q_desired" in result:  # a simulation: the tracking error
        e, unit, scale = result["q_desired"] - result["q"], "tracking error (mrad)", 1e3
    else:  # a recorded log: the joints' velocities
        e, unit, scale = result["v"], "velocity (rad/s)", 1.0
    for j, name in enumerate(_names(result, "position_names", e.shape[1], "q")):
        axes[0].plot(t, scale * e[:, j], color=_color(j), lw=1, label=name)
    axes[0].set_ylabel(unit)
    r = result["residual"][:, 0]
    th = result["threshold"][:, 0] if "threshold" in result else None
    t_d = _detection_time(result)
    lo, hi = _zoom_window(result, t_d)
    inside = (t >= lo) & (t <= hi)
    for ax, span in ((axes[1], slice(None)), (axes[2], inside)):
        if th is not None:
            ax.fill_between(
                t[span],
                -th[span],
                th[span],
                color="tab:green",
                alpha=0.25,
                label="band ±th (no alarm inside)",
            )
        ax.plot(t[span], r[span], color="k", lw=1.2, label="residual $r_E$ (16)")
        ax.set_ylabel("energy (J)")
        ax.grid(alpha=0.3)
    if th is not None:
        finite = th[inside][np.isfinite(th[inside])]
        if finite.size and finite.max() > 0:  # an all-invalid log has no band to zoom on
            axes[2].set_ylim(-4.0 * float(finite.max()), 4.0 * float(finite.max()))
    if np.isfinite(lo) and np.isfinite(hi) and hi > lo:
        axes[2].set_xlim(lo, hi)
    axes[2].set_xlabel("time (s)")
    axes[1].sharex(axes[0])
    axes[2].set_title("zoom: where the residual leaves the band", fontsize=9)
    for k, ax in enumerate(axes):
        _mark_events(ax, result, label=k != 0)
    axes[0].legend(loc="upper left", fontsize=8, ncol=4)
    axes[1].legend(loc="best", fontsize=8, ncol=2)
    axes[2].legend(loc="upper left", fontsize=8, ncol=2)
    axes[0].set_title(title or "Energy residual and threshold")
    return _save(fig, path)


def plot_observer(result, path=None, *, title: str | None = None) -> Figure | None:
    """Both residuals of one run: the energy residual r_E with its band, and the momentum
    observer's r_i per joint with their bands ±th_i, the injected fault torque (ground
    truth, dotted, where logged and actuator j drives joint j) and each method's
    detection instant. None (nothing written) for a run without the observer.

    Args:
        result: a :class:`~drake_fdi.results.SimulationResult` (of a simulation or of
            :func:`~drake_fdi.offline.analyze_log`).
        path: a PNG file to write, or None.
        title: the figure's title (default: what it shows).
    """
    if "observer_residual" not in result:
        return None
    t = result.time
    fig = Figure(figsize=(9, 6.5), layout="constrained")
    top, bottom = fig.subplots(2, 1, sharex=True)
    r_e = result["residual"][:, 0]
    if "threshold" in result:
        th = result["threshold"][:, 0]
        top.fill_between(t, -th, th, color="tab:green", alpha=0.25, label="band ±th")
    top.plot(t, r_e, color="k", lw=1.1, label="energy residual $r_E$ (16)")
    top.set_ylabel("energy (J)")
    r = result["observer_residual"]
    names = _names(result, "position_names", r.shape[1], "q")
    thresholds = result.metadata.get("observer_thresholds") or []
    bands = result.data.get("observer_threshold")  # None without the sampled monitor
    for j, name in enumerate(names):
        bottom.plot(t, r[:, j], color=_color(j), lw=1.1, label=f"observer $r_{{{name}}}$")
        if bands is not None:  # the band th_i(t), which may follow the motion
            bottom.plot(t, bands[:, j], color=_color(j), lw=0.8, ls="--", alpha=0.6)
            bottom.plot(t, -bands[:, j], color=_color(j), lw=0.8, ls="--", alpha=0.6)
        elif len(thresholds) == r.shape[1]:
            bottom.axhline(thresholds[j], color=_color(j), lw=0.8, ls="--", alpha=0.6)
            bottom.axhline(-thresholds[j], color=_color(j), lw=0.8, ls="--", alpha=0.6)
    actuated = list(result.metadata.get("actuator_names", []))
    if "fault_actuation" in result and actuated == names:  # actuator j drives joint j
        f = result["fault_actuation"]
        for j in range(f.shape[1]):
            if np.any(f[:, j]):
                bottom.plot(
                    t,
                    f[:, j],
                    color=_color(j),
                    lw=0.8,
                    ls=":",
                    label=f"injected fault torque on {names[j]}",
                )
    bottom.set_ylabel("generalized torque (N m)")
    bottom.set_xlabel("time (s)")
    for ax, key in ((top, "detection_time"), (bottom, "observer_detection_time")):
        for k, onset in enumerate(_onsets(result)):
            ax.axvline(onset, color="0.35", ls=":", lw=1.2, label="fault onset" if k == 0 else None)
        if key in result and np.isfinite(result[key][-1, 0]):
            t_d = float(result[key][-1, 0])
            ax.axvline(t_d, color="tab:red", lw=1.2, label=f"detected at {t_d:.3f} s")
        ax.grid(alpha=0.3)
        ax.legend(loc="upper left", fontsize=8, ncol=2)
    top.set_title(title or "Energy residual and momentum observer on the same run")
    return _save(fig, path)


def _verdict(diagnosis) -> str:
    """What the monitor concluded, for a figure's title."""
    if diagnosis is None or diagnosis.status is None:
        return ""
    if diagnosis.status == Status.ISOLATED:
        text = "isolated " + ", ".join(diagnosis.isolated_faults)
    elif diagnosis.status == Status.UNKNOWN:
        text = f"unknown fault (best fit R² = {diagnosis.fit_quality:.3f})"
    else:
        text = diagnosis.status.label
    return text + (" [partial: the run ended within the horizon]" if diagnosis.partial else "")


def plot_isolation(result, path=None, *, title: str | None = None) -> Figure | None:
    """Residual evolution since t_F against the isolated patterns, and σ per pattern.

    Uses the logged ``fault_energy``, ``pattern_energy`` (the isolator's) and its final
    outputs; pattern labels come from ``result.pattern_labels``. The title ends with
    what the monitor concluded (``result.diagnosis``): the isolated patterns, or, when
    the verdict is *unknown*, "unknown fault" and the R² of the best fit, whose patterns
    (the non-negative least-squares magnitudes over all patterns) are drawn instead.
    Returns None (and writes nothing) when no fault was detected.

    Args:
        result: a :class:`~drake_fdi.results.SimulationResult` (of a simulation or of
            :func:`~drake_fdi.offline.analyze_log`).
        path: a PNG file to write, or None.
        title: the figure's title (default: what it shows).
    """
    t_f = _detection_time(result)
    if t_f is None:
        return None
    t = result.time
    labels = result.pattern_labels
    sigma = result["correlation"][-1]
    isolated = result["isolated"][-1] > 0.5
    magnitude = result["magnitude"][-1]
    diagnosis = result.diagnosis
    unknown = diagnosis is not None and diagnosis.status == Status.UNKNOWN
    if unknown:  # nothing is isolated: show what the monitor thinks, the best fit
        magnitude = np.zeros(len(labels))
        magnitude[: len(diagnosis.best_fit)] = diagnosis.best_fit
        shown, kind = magnitude > 0, "best fit: "
    else:
        shown, kind = isolated, ""
    fig = Figure(figsize=(11, 4.4), layout="constrained")
    ax, bars = fig.subplots(1, 2, gridspec_kw={"width_ratios": [2, 1]})
    after = t >= t_f
    w = result["fault_energy"][:, 0]
    ax.plot(
        t[after],
        w[after] - np.interp(t_f, t, w),
        color="k",
        lw=2,
        label="residual since detection $W(t) - W(t_F)$",
    )
    e = result["pattern_energy"]
    total = np.zeros(after.sum())
    for j, label in enumerate(labels):
        if shown[j]:
            part = magnitude[j] * (e[after, j] - np.interp(t_f, t, e[:, j]))
            total += part
            name = f"{kind}{label} ({describe_pattern(label)}), K = {magnitude[j]:.4g}"
            ax.plot(t[after], part, lw=1.2, ls="--", label=name)
    if unknown:
        ax.plot(
            t[after],
            total,
            color="tab:red",
            lw=1,
            ls=":",
            label=f"sum of the best fit: R² = {diagnosis.fit_quality:.3f} of the residual",
        )
    elif shown.sum() > 1:
        ax.plot(t[after], total, color="tab:red", lw=1, ls=":", label="sum of the patterns")
    ax.axvline(t_f, color="tab:red", lw=1, label=f"detected at {t_f:.3f} s")
    ax.set_xlabel("time (s)")
    ax.set_ylabel("energy since detection (J)")
    ax.grid(alpha=0.3)
    ax.legend(fontsize=8, loc="best")
    colors = [
        "tab:red" if i else "tab:orange" if unknown and s else "0.6"
        for i, s in zip(isolated, shown, strict=True)
    ]
    bars.bar(range(len(labels)), sigma, color=colors)
    bars.set_xticks(range(len(labels)), labels, rotation=30 if len(labels) > 4 else 0, fontsize=8)
    bars.axhline(0, color="k", lw=0.8)
    bars.set_ylim(-1, 1.05)
    bars.set_ylabel("correlation σ (eq. 23)")
    legend = "orange: the best fit (none isolated)" if unknown else "red: isolated"
    bars.set_title(f"{legend}\nf1 resistance, f2 efficiency", fontsize=9)
    bars.grid(alpha=0.3, axis="y")
    verdict = _verdict(diagnosis)
    heading = title or "Fault isolation"
    fig.suptitle(f"{heading} — concluded: {verdict}" if verdict else heading)
    return _save(fig, path)


def plot_identification(
    t,
    residuals: dict,
    *,
    block: float,
    path=None,
    title: str | None = None,
    band: float | None = None,
) -> Figure:
    """The windowed residual r_E of a nominal log under several models (e.g. ``{"prior":
    ..., "identified": ...}``), with the cross-validation's alternating blocks shaded
    (white: fold 0, grey: fold 1) and, with ``band``, the threshold ±band. Returns the
    Figure; saves a PNG if ``path``.

    Args:
        t: the log's sample times (N,).
        residuals: {model name: r_E at those times (N,)}.
        block: the cross-validation's block length (s).
        path: a PNG file to write, or None.
        title: the figure's title (default: what it shows).
        band: the threshold (J) to draw as ±band: a number, or one per sample (a band
            that follows the motion); None: none.
    """
    t = np.asarray(t)
    fig = Figure(figsize=(9, 4.2), layout="constrained")
    ax = fig.subplots()
    k = 0
    while t[0] + k * block < t[-1]:
        if k % 2:
            ax.axvspan(
                t[0] + k * block,
                min(t[0] + (k + 1) * block, t[-1]),
                color="0.92",
                lw=0,
                label=f"grey / white: the cross-validation's {block:g} s blocks, each fold "
                "held out in turn"
                if k == 1
                else None,
            )
        k += 1
    for j, (name, r) in enumerate(residuals.items()):
        r = np.asarray(r, dtype=float)
        finite = r[np.isfinite(r)]
        what = (
            f"std {np.std(finite):.3g} J, max |r| {np.max(np.abs(finite)):.3g} J"
            if finite.size
            else "no valid sample"
        )
        ax.plot(t, r, color=_color(j), lw=1.0 if j else 0.8, label=f"{name}: {what}")
    ax.axhline(0, color="k", lw=0.6)
    if band is not None:
        band = np.broadcast_to(np.asarray(band, dtype=float), t.shape)
        what = f"±{band[0]:.3g} J" if np.all(band == band[0]) else "following the motion"
        for sign in (1, -1):
            ax.plot(
                t,
                sign * band,
                color="k",
                ls="--",
                lw=0.8,
                label=f"band {what}" if sign > 0 else None,
            )
    ax.set_xlabel("time (s)")
    ax.set_ylabel("residual $r_E$ (J)")
    ax.grid(alpha=0.3)
    ax.legend(fontsize=8, loc="upper left")
    ax.set_title(
        title
        or f"Fault-free residual before and after identification "
        f"(shading: alternating {block:g} s cross-validation blocks)",
        fontsize=10,
    )
    return _save(fig, path)


def plot_roc(metrics: dict, path=None, *, extra: dict | None = None) -> Figure:
    """The ROC of a campaign (false-alarm rate vs detection rate over the threshold
    sweep); ``extra``: more {name: roc dict} curves on the same axes (e.g. another
    residual). Returns the Figure; saves a PNG if ``path``.

    Args:
        metrics: a campaign's metrics (:func:`~drake_fdi.metrics.compute_metrics`).
        path: a PNG file to write, or None.
        extra: more curves, {name: a roc dict as ``metrics["roc"]``}.
    """
    fig = Figure(figsize=(5.5, 4.6), layout="constrained")
    ax = fig.subplots()
    curves = {"energy residual": metrics["roc"], **(extra or {})}
    for j, (name, roc) in enumerate(curves.items()):
        far = np.array([np.nan if v is None else v for v in roc["false_alarm_rate"]])
        dr = np.array([np.nan if v is None else v for v in roc["detection_rate"]])
        ax.plot(far, dr, "-o", ms=2.5, color=_color(j), label=name)
    ax.plot([0, 1], [0, 1], color="0.7", lw=0.8, ls=":")
    ax.set_xlabel("false-alarm rate (nominal runs with an alarm)")
    ax.set_ylabel(f"detection rate within {metrics['deadline']:g} s")
    ax.set_xlim(-0.02, 1.02)
    ax.set_ylim(-0.02, 1.02)
    ax.grid(alpha=0.3)
    ax.legend(fontsize=8, loc="lower right")
    ax.set_title(
        f"ROC over a constant threshold ({metrics['roc']['nominal_runs']} nominal, "
        f"{metrics['roc']['faulty_runs']} faulty runs)",
        fontsize=9,
    )
    return _save(fig, path)


def plot_delays(metrics: dict, path=None) -> Figure:
    """Histogram of the detection delays (ms) of a campaign, with its median, 95th
    percentile and deadline marked ("no detection" written in the figure when there are
    none). Returns the Figure; saves a PNG if ``path``.

    Args:
        metrics: a campaign's metrics (:func:`~drake_fdi.metrics.compute_metrics`).
        path: a PNG file to write, or None.
    """
    fig = Figure(figsize=(5.5, 3.6), layout="constrained")
    ax = fig.subplots()
    delays = 1e3 * np.asarray(metrics["delays"], dtype=float)
    deadline = metrics.get("deadline")
    if len(delays):
        ax.hist(delays, bins=min(40, max(5, len(delays) // 3)), color="tab:blue", alpha=0.8)
        for q, ls, what in (
            (metrics["delay_median"], "-", "median"),
            (metrics["delay_p95"], "--", "95th percentile"),
        ):
            if q is not None:
                ax.axvline(1e3 * q, color="tab:red", ls=ls, lw=1, label=f"{what} {1e3 * q:.0f} ms")
        if deadline is not None:
            ax.axvline(
                1e3 * deadline, color="k", ls=":", lw=1.2, label=f"deadline {1e3 * deadline:g} ms"
            )
        ax.legend(fontsize=8, loc="upper right")
    else:
        faulty = metrics.get("faulty_runs", 0)
        ax.text(
            0.5,
            0.5,
            f"no detection: none of the {faulty} faulty runs was detected after its onset"
            if faulty
            else "no detection: no faulty runs",
            transform=ax.transAxes,
            ha="center",
            va="center",
            fontsize=9,
            color="0.3",
        )
    ax.set_xlabel("detection delay after the onset (ms)")
    ax.set_ylabel("runs")
    ax.grid(alpha=0.3)
    return _save(fig, path)


def plot_confusion(metrics: dict, path=None) -> Figure:
    """The isolation confusion matrix of a campaign (counts): rows the true faults, the
    columns in the same order first (right verdicts on the diagonal), then the other
    conclusions (:func:`~drake_fdi.metrics.confusion_columns`); white text on dark
    cells. Returns the Figure; saves a PNG if ``path``.

    Args:
        metrics: a campaign's metrics (:func:`~drake_fdi.metrics.compute_metrics`).
        path: a PNG file to write, or None.
    """
    from drake_fdi.metrics import confusion_columns

    confusion = metrics["confusion"]
    rows = list(confusion)
    columns = confusion_columns(confusion)
    counts = np.array([[confusion[r].get(c, 0) for c in columns] for r in rows], dtype=float)
    # room for the labels (a robot's joint names are long; the columns' are rotated)
    tall = 0.06 * max((len(c) for c in columns), default=0)
    wide = 0.07 * max((len(r) for r in rows), default=0)
    fig = Figure(
        figsize=(1.6 + wide + 1.1 * max(1, len(columns)), 1.4 + tall + 0.5 * max(1, len(rows))),
        layout="constrained",
    )
    ax = fig.subplots()
    if counts.size:
        ax.imshow(counts, cmap="Blues", aspect="auto")
        dark = 0.5 * counts.max()
        for i in range(len(rows)):
            for j in range(len(columns)):
                ax.text(
                    j,
                    i,
                    f"{int(counts[i, j])}",
                    ha="center",
                    va="center",
                    fontsize=9,
                    color="white" if counts[i, j] > dark else "black",
                )
    ax.set_xticks(range(len(columns)), columns, rotation=30, ha="right", fontsize=8)
    ax.set_yticks(range(len(rows)), rows, fontsize=8)
    ax.set_xlabel("concluded")
    ax.set_ylabel("true fault")
    return _save(fig, path)
