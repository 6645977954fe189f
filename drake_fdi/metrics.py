"""Figures of merit of a fault monitor over many runs (pure numpy; campaign results or any
list of run records).

The runs are :class:`~drake_fdi.campaign.records.RunRecord` objects (what a campaign writes per
run; plain dicts of that schema are read through :meth:`RunRecord.from_dict`). A method's
metrics read a run through :func:`method_view`: its diagnosis and the series the ROC
thresholds (the energy residual, or a normalized margin). Definitions, with the
deadline D (1 s by default):

- **false-alarm rate**: the share of nominal (fault-free) runs with an alarm, with its
  exact one-sided 95 % upper confidence bound (Clopper–Pearson: 0 of 100 runs bounds
  the rate at 2.95 %); **false alarms per hour**: alarms raised while no fault was
  active (nominal runs, and faulty runs before their onset) per hour of such operation.
- **detection rate**: the share of faulty runs detected in [onset, onset + D];
  **missed-detection rate** = 1 − detection rate (an alarm before the onset is a false
  alarm, not a detection). Also per fault kind, actuator and magnitude bin.
- **detection delay**: detection time − onset over the runs detected after the onset
  (median and 95th percentile, and the histogram).
- **isolation confusion matrix**: true pattern label → what the monitor concluded:
  the isolated set (``"J1-f2"``, ``"J1-f1+J2-f1"``), ``"unknown"``, or ``"not detected"``;
  **isolation accuracy**: the share of faulty runs detected after the onset whose isolated
  set is exactly the true pattern.
- **identification error**: |K̂ − K| / K on the correctly isolated runs (median, p95).
- **ROC**: for a constant threshold th swept over a grid, (false-alarm rate, detection
  rate) computed from each run's stored residual — no re-simulation: a nominal run alarms
  iff max |r_E| > th; a faulty run is detected iff |r_E| exceeds th in [onset, onset + D]
  and not before the onset. A run whose series is incomplete (a NaN, or shorter than
  the run) is left out of the ROC, and counted (``roc["incomplete_runs"]``).
"""

from __future__ import annotations

import math
from collections import Counter, defaultdict
from dataclasses import dataclass

import numpy as np

from drake_fdi.campaign.records import RunRecord
from drake_fdi.diagnosis import Diagnosis, Status, combine_diagnoses

__all__ = [
    "METHODS",
    "MethodView",
    "compute_metrics",
    "confusion_columns",
    "confusion_label",
    "method_view",
    "metrics_markdown",
    "roc_curve",
]

#: The methods whose metrics a campaign reports.
METHODS = ("energy", "observer", "combined")


@dataclass(frozen=True)
class MethodView:
    """One run as one method's metrics read it.

    Attributes:
        record: the run.
        diagnosis: the method's verdict (None for a failed run).
        time: the sample times (s) of ``residual``.
        residual: what the ROC sweeps a constant threshold over: |r_E| (J) for
            ``"energy"``, a margin normalized by the thresholds (1 = at a threshold) for
            ``"observer"`` and ``"combined"``.
    """

    record: RunRecord
    diagnosis: Diagnosis | None
    time: np.ndarray
    residual: np.ndarray

    @property
    def complete(self) -> bool:
        """The series covers the whole run and every sample is a number (a truncated
        or NaN series would bias the ROC)."""
        t, r = self.time, self.residual
        if len(t) < 2 or len(r) != len(t) or not np.isfinite(r).all():
            return False
        step = float(np.median(np.diff(t)))
        return t[-1] + 1.5 * step >= (self.record.duration or 0.0)


def _as_record(r) -> RunRecord:
    if isinstance(r, RunRecord):
        return r
    if isinstance(r, dict):
        return RunRecord.from_dict(r, source=f"record {r.get('index')}")
    raise TypeError(f"records must be RunRecords (or their dicts), got {type(r).__name__}")


def _records(records) -> list[RunRecord]:
    if isinstance(records, RunRecord | dict | str | bytes) or not hasattr(records, "__iter__"):
        raise TypeError(f"records must be a list of RunRecords, got {type(records).__name__}")
    return [_as_record(r) for r in records]


def _views(items) -> list[MethodView]:
    """``items`` as views: MethodViews kept, records read as the energy method's."""
    items = list(items)
    if all(isinstance(v, MethodView) for v in items):
        return items
    return method_view(items, "energy")


def _detection(diagnosis: Diagnosis | None):
    t = None if diagnosis is None else diagnosis.detection_time
    return None if t is None or not math.isfinite(t) else float(t)


#: The conclusions that are not a set of patterns, in the order a confusion matrix
#: shows them (after the patterns).
_OTHER_VERDICTS = ("unknown", "false alarm", "not detected")


def confusion_columns(confusion: dict) -> list[str]:
    """The columns of a confusion matrix ({true label: {concluded: count}}): the true
    labels in the rows' order first (a right verdict is on the diagonal), then the other
    isolated sets (sorted), then ``unknown``, ``false alarm`` and ``not detected``.

    Args:
        confusion: ``metrics["confusion"]`` (:func:`compute_metrics`).
    """
    rows = list(confusion)
    concluded = {c for row in confusion.values() for c in row}
    others = sorted(concluded - set(rows) - set(_OTHER_VERDICTS))
    return rows + others + [c for c in _OTHER_VERDICTS if c in concluded and c not in rows]


def confusion_label(run) -> str:
    """What the monitor concluded on a run (a RunRecord, read for the energy monitor, or
    a MethodView): the isolated set, ``unknown``, ``not detected`` (or ``false alarm``
    for a detection before the onset).

    Args:
        run: a :class:`~drake_fdi.campaign.records.RunRecord` or its dict (the energy
            monitor's verdict), or a :class:`MethodView` of any method; a failed run is
            ``not detected``.
    """
    view = run if isinstance(run, MethodView) else method_view([run], "energy")[0]
    d = view.diagnosis
    t_d = _detection(d)
    fault = view.record.fault
    if t_d is None:
        return "not detected"
    if fault is not None and t_d < fault.start:
        return "false alarm"
    isolated = [lab for lab, i in zip(d.labels, d.isolated, strict=True) if i]
    if d.status == Status.UNKNOWN or not isolated:
        return "unknown"
    return "+".join(sorted(isolated))


def _quantiles(values) -> dict:
    if not values:
        return {"n": 0, "median": None, "p95": None, "max": None}
    a = np.asarray(values, dtype=float)
    return {
        "n": len(a),
        "median": float(np.median(a)),
        "p95": float(np.quantile(a, 0.95)),
        "max": float(a.max()),
    }


def roc_curve(runs, *, deadline: float = 1.0, thresholds=None) -> dict:
    """(threshold, false-alarm rate, detection rate) from the stored series of ``runs``
    (RunRecords, read for the energy monitor, or the MethodViews of a method). Runs whose
    series is incomplete are left out and listed in ``incomplete_runs``.

    Args:
        runs: RunRecords (or their dicts), or the :class:`MethodView` objects of one
            method (:func:`method_view`), not a mix; failed runs are left out.
        deadline: D (s): at a threshold th a faulty run counts as detected when its
            series exceeds th in [onset, onset + D] and not before the onset.
        thresholds: the constant thresholds swept, in the series' units (J for
            ``"energy"``, a factor on the thresholds for the others); None: 60
            log-spaced from half the smallest to twice the largest positive peak of the
            series (1e-3 to 1 when there is none).
    """
    views = [v for v in _views(runs) if v.record.ok]
    incomplete = sorted(v.record.index for v in views if not v.complete)
    views = [v for v in views if v.complete]
    nominal = [v for v in views if v.record.fault is None]
    faulty = [v for v in views if v.record.fault is not None]
    peaks_nominal = [float(np.max(np.abs(v.residual))) for v in nominal]
    before, within = [], []
    for v in faulty:
        t, res = v.time, np.abs(v.residual)
        onset = v.record.fault.start
        pre = res[t < onset]
        post = res[(t >= onset) & (t <= onset + deadline)]
        before.append(float(pre.max()) if len(pre) else 0.0)
        within.append(float(post.max()) if len(post) else 0.0)
    if thresholds is None:
        peaks = np.array(peaks_nominal + before + within)
        peaks = peaks[peaks > 0]
        lo, hi = (peaks.min() * 0.5, peaks.max() * 2.0) if len(peaks) else (1e-3, 1.0)
        thresholds = np.geomspace(lo, hi, 60)
    thresholds = np.asarray(thresholds, dtype=float)
    far, dr = [], []
    for th in thresholds:
        far.append(float(np.mean([p > th for p in peaks_nominal])) if nominal else None)
        dr.append(
            float(np.mean([b <= th < w for b, w in zip(before, within, strict=True)]))
            if faulty
            else None
        )
    return {
        "threshold": thresholds.tolist(),
        "false_alarm_rate": far,
        "detection_rate": dr,
        "nominal_runs": len(nominal),
        "faulty_runs": len(faulty),
        "incomplete_runs": incomplete,
    }


def method_view(records, method: str) -> list[MethodView]:
    """``records`` as the metrics read them for ``method``: ``"energy"`` (the energy
    monitor's diagnosis and |r_E|), ``"observer"`` (the momentum observer's diagnosis
    and its normalized margin max_i |r_i|/th_i, so that the ROC sweeps a factor on the
    per-joint thresholds) or ``"combined"`` (an alarm when either detects, the isolation
    of :func:`~drake_fdi.diagnosis.combine_diagnoses`: the simpler verdict of those that
    isolated, the observer's on a tie; the ROC sweeps a
    common factor on both thresholds: the larger of r_E/th and the observer's margin).

    Args:
        records: RunRecords or their dicts, an iterable (one record alone is a
            TypeError).
        method: one of :data:`METHODS`.

    Raises:
        ValueError: ``method`` is unknown, or a completed run has no observer for
            ``"observer"`` or ``"combined"``.
    """
    if method not in METHODS:
        raise ValueError(f"method must be one of {sorted(METHODS)}, got {method!r}")
    out = []
    for r in _records(records):
        time = np.asarray(r.residual_time, dtype=float)
        if not r.ok:
            out.append(MethodView(r, None, time, np.asarray(r.residual, dtype=float)))
            continue
        if method != "energy" and (r.observer_diagnosis is None or r.observer_margin is None):
            raise ValueError(
                f"record {r.index} has no 'observer_diagnosis' (run without the observer: "
                "monitor.observe)"
            )
        if method == "energy":
            out.append(MethodView(r, r.diagnosis, time, np.abs(np.asarray(r.residual))))
        elif method == "observer":
            margin = np.asarray(r.observer_margin, dtype=float)
            out.append(MethodView(r, r.observer_diagnosis, time, margin))
        else:
            out.append(_combined(r, time))
    return out


def _combined(record: RunRecord, time) -> MethodView:
    """Both monitors on one run, by :func:`~drake_fdi.diagnosis.combine_diagnoses`: the
    alarm of whichever detects first, the isolation of the observer where it isolated,
    else the energy monitor's."""
    diagnosis = combine_diagnoses(record.diagnosis, record.observer_diagnosis).diagnosis
    # the ROC of "either alarms": each residual over its own threshold, the larger
    r_e = np.abs(np.asarray(record.residual, dtype=float))
    th_e = np.asarray(record.threshold or [1.0] * len(r_e), dtype=float)
    r_o = np.asarray(record.observer_margin, dtype=float)
    margin = np.maximum(r_e / np.where(th_e > 0, th_e, 1.0), r_o)  # NaN stays NaN
    return MethodView(record, diagnosis, time, margin)


def compute_metrics(
    records,
    *,
    deadline: float = 1.0,
    magnitude_bins=None,
    thresholds=None,
    method: str = "energy",
) -> dict:
    """The metrics of the module docstring over ``records`` (RunRecords; failed runs are
    counted and left out of the rates), for ``method`` (see :func:`method_view`).

    Args:
        records: the runs, as for :func:`method_view`.
        deadline: D (s) of the module docstring: a detection counts within
            [onset, onset + D]; the ROC's too.
        magnitude_bins: increasing edges of the fault-size bins of
            ``detection_by["magnitude"]``, each bin [lo, hi) (open-ended below the first
            edge and above the last); None: one bin per size (to 3 significant digits).
        thresholds: the ROC's thresholds, as for :func:`roc_curve`.
        method: ``"energy"``, ``"observer"`` or ``"combined"`` (:func:`method_view`).
    """
    views = method_view(records, method)
    ok = [v for v in views if v.record.ok]
    nominal = [v for v in ok if v.record.fault is None]
    faulty = [v for v in ok if v.record.fault is not None]
    alarms_nominal = sum(_detection(v.diagnosis) is not None for v in nominal)
    fault_free_hours = sum(v.record.duration for v in nominal) / 3600.0
    false_alarms = alarms_nominal
    for v in faulty:
        fault_free_hours += v.record.fault.start / 3600.0
        t_d = _detection(v.diagnosis)
        if t_d is not None and t_d < v.record.fault.start:
            false_alarms += 1
    delays, identification, groups = [], [], defaultdict(list)
    confusion = defaultdict(Counter)
    isolated_right = detected_after = 0
    for v in faulty:
        f = v.record.fault
        t_d = _detection(v.diagnosis)
        hit = t_d is not None and f.start <= t_d <= f.start + deadline
        if t_d is not None and t_d >= f.start:
            delays.append(t_d - f.start)
            detected_after += 1
        label = confusion_label(v)
        confusion[f.label][label] += 1
        if label == f.label:
            isolated_right += 1
            k = dict(zip(v.diagnosis.labels, v.diagnosis.magnitude, strict=True))
            identification.append(abs(k[label] - f.size) / f.size)
        groups[("kind", f.kind)].append(hit)
        groups[("actuator", _actuator(f))].append(hit)
        groups[("magnitude", _bin(f.size, magnitude_bins))].append(hit)
    by = defaultdict(dict)
    for (what, key), hits in sorted(groups.items(), key=lambda kv: (kv[0][0], str(kv[0][1]))):
        by[what][str(key)] = {
            "runs": len(hits),
            "detection_rate": float(np.mean(hits)),
            "missed_detection_rate": 1.0 - float(np.mean(hits)),
        }
    detection_rate = (
        float(np.mean([g for k, v in groups.items() if k[0] == "kind" for g in v]))
        if faulty
        else None
    )
    delay = _quantiles(delays)
    roc = roc_curve(views, deadline=deadline, thresholds=thresholds)
    return {
        "runs": len(views),
        "failed": len(views) - len(ok),
        "nominal_runs": len(nominal),
        "faulty_runs": len(faulty),
        "deadline": deadline,
        "nominal_alarms": alarms_nominal,
        "false_alarm_rate": alarms_nominal / len(nominal) if nominal else None,
        "false_alarm_rate_upper_95": (
            clopper_pearson_upper(alarms_nominal, len(nominal)) if nominal else None
        ),
        "false_alarms": false_alarms,
        "false_alarms_per_hour": false_alarms / fault_free_hours if fault_free_hours else None,
        "detection_rate": detection_rate,
        "missed_detection_rate": None if detection_rate is None else 1.0 - detection_rate,
        "detection_by": dict(by),
        "delay_median": delay["median"],
        "delay_p95": delay["p95"],
        "delays": delays,
        "isolation_accuracy": isolated_right / detected_after if detected_after else None,
        "confusion": {k: dict(v) for k, v in sorted(confusion.items())},
        "identification_error": _quantiles(identification),
        "roc": roc,
        "incomplete_runs": roc["incomplete_runs"],
        "errors": [
            {"index": v.record.index, "error": v.record.error} for v in views if not v.record.ok
        ],
    }


def _actuator(fault) -> str:
    """ "INDEX (NAME)": the actuator's index and the name its pattern labels give it."""
    name = fault.label.rsplit("-", 1)[0] if fault.label and "-" in fault.label else ""
    return f"{fault.actuator} ({name})" if name else str(fault.actuator)


def clopper_pearson_upper(alarms: int, runs: int, *, confidence: float = 0.95) -> float:
    """The one-sided upper confidence bound of a false-alarm rate (Clopper–Pearson,
    exact): the rate p for which seeing at most ``alarms`` alarms in ``runs`` runs has
    probability 1 − ``confidence``. 0 alarms in 100 runs: 2.95 %.

    Args:
        alarms: the runs that alarmed, 0 ≤ alarms ≤ runs.
        runs: the nominal runs, ≥ 1.
        confidence: in (0, 1).
    """
    from scipy.stats import beta

    if not (isinstance(runs, int) and runs >= 1 and isinstance(alarms, int)) or not (
        0 <= alarms <= runs
    ):
        raise ValueError(
            "alarms and runs must be integers with 0 <= alarms <= runs and runs >= 1, got "
            f"{alarms!r}, {runs!r}"
        )
    if not 0.0 < confidence < 1.0:
        raise ValueError(f"confidence must be in (0, 1), got {confidence!r}")
    if alarms == runs:
        return 1.0
    return float(beta.ppf(confidence, alarms + 1, runs - alarms))


def _bin(magnitude, bins) -> str:
    if bins is None:
        return f"{magnitude:.3g}"
    edges = np.asarray(bins, dtype=float)
    k = int(np.searchsorted(edges, magnitude, side="right"))
    lo = edges[k - 1] if k > 0 else -math.inf
    hi = edges[k] if k < len(edges) else math.inf
    return f"[{lo:g}, {hi:g})"


def metrics_markdown(m: dict, *, title: str = "Campaign metrics") -> str:
    """A report of :func:`compute_metrics`'s result.

    Args:
        m: the dict :func:`compute_metrics` returns (or ``metrics.json`` read back).
        title: the report's heading (a campaign names the method's in ``observer/``
            and ``combined/``).
    """

    def pct(x):
        return "—" if x is None else f"{100 * x:.1f} %"

    def sec(x):
        return "—" if x is None else f"{1e3 * x:.1f} ms"

    per_hour = m["false_alarms_per_hour"]
    per_hour = "—" if per_hour is None else f"{per_hour:.3g}"
    lines = [
        f"# {title}",
        "",
        f"{m['runs']} runs ({m['nominal_runs']} nominal, {m['faulty_runs']} faulty, "
        f"{m['failed']} failed); detection deadline {m['deadline']:g} s.",
        "",
        "| metric | value |",
        "|---|---|",
        f"| false-alarm rate (nominal runs with an alarm) | {pct(m['false_alarm_rate'])} "
        f"({m['nominal_alarms']} of {m['nominal_runs']}; 95 % upper bound "
        f"{pct(m['false_alarm_rate_upper_95'])}) |",
        f"| false alarms per hour of fault-free operation | {per_hour} |",
        f"| detection rate within {m['deadline']:g} s | {pct(m['detection_rate'])} |",
        f"| missed-detection rate | {pct(m['missed_detection_rate'])} |",
        f"| detection delay, median / 95th percentile | {sec(m['delay_median'])} / "
        f"{sec(m['delay_p95'])} |",
        "| isolation accuracy (right joint and kind, of the faulty runs detected) | "
        f"{pct(m['isolation_accuracy'])} |",
        f"| identification error, median / 95th percentile | "
        f"{pct(m['identification_error']['median'])} / "
        f"{pct(m['identification_error']['p95'])} |",
        "",
    ]
    for what, rows in m["detection_by"].items():
        lines += [
            f"Detection by {what}:",
            "",
            f"| {what} | runs | detection rate |",
            "|---|---|---|",
        ]
        lines += [f"| {k} | {v['runs']} | {pct(v['detection_rate'])} |" for k, v in rows.items()]
        lines.append("")
    if m["confusion"]:
        columns = confusion_columns(m["confusion"])
        lines += [
            "Isolation (rows: true pattern; columns: the monitor's conclusion):",
            "",
            "| true \\ concluded | " + " | ".join(columns) + " |",
            "|---|" + "---|" * len(columns),
        ]
        for true, row in m["confusion"].items():
            lines.append(f"| {true} | " + " | ".join(str(row.get(c, 0)) for c in columns) + " |")
        lines.append("")
    if not m["delays"]:
        lines += [
            (
                f"No detection: none of the {m['faulty_runs']} faulty runs was detected "
                "after its onset, so there are no detection delays (delays.png is empty)."
            )
            if m["faulty_runs"]
            else "No faulty runs, so no detection delays (delays.png is empty).",
            "",
        ]
    incomplete = m.get("incomplete_runs", [])
    if incomplete:
        lines += [
            f"Left out of the ROC: {len(incomplete)} run(s) whose stored residual is "
            f"incomplete (a NaN, or shorter than the run): "
            + ", ".join(str(i) for i in incomplete)
            + ".",
            "",
        ]
    if m["errors"]:
        lines += [
            f"Failed runs ({len(m['errors'])}; rerunning the campaign retries them):",
            "",
        ] + [f"- run {e['index']}: {e['error']}" for e in m["errors"]]
    return "\n".join(lines) + "\n"
