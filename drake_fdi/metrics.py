"""Figures of merit of a fault monitor over many runs (pure numpy; campaign results or any
list of run records).

A run record is a dict (what :mod:`drake_fdi.campaign` writes per run):
``{"status": "ok" | "failed", "duration": s, "fault": None | {"kind", "actuator",
"start", "magnitude", "label"}, "diagnosis": Diagnosis.to_dict(), "residual_time": [...],
"residual": [...], "threshold": [...]}`` (the residual and threshold sampled sparsely,
for the ROC). Definitions, with the deadline D (1 s by default):

- **false-alarm rate**: the share of nominal (fault-free) runs with an alarm; **false
  alarms per hour**: alarms raised while no fault was active (nominal runs, and faulty
  runs before their onset) per hour of such operation.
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
  and not before the onset.
"""

from __future__ import annotations

import math
from collections import Counter, defaultdict

import numpy as np

__all__ = [
    "METHODS",
    "compute_metrics",
    "confusion_label",
    "method_view",
    "metrics_markdown",
    "roc_curve",
]


def _ok(records):
    return [r for r in records if r.get("status") == "ok"]


def _detection(record):
    t = record["diagnosis"].get("detection_time")
    return None if t is None or not math.isfinite(t) else float(t)


def confusion_label(record) -> str:
    """What the monitor concluded on a run: the isolated set, ``unknown``, ``not detected``
    (or ``false alarm`` for a detection before the onset)."""
    t_d = _detection(record)
    fault = record.get("fault")
    if t_d is None:
        return "not detected"
    if fault is not None and t_d < fault["start"]:
        return "false alarm"
    d = record["diagnosis"]
    isolated = [lab for lab, i in zip(d.get("labels", []), d.get("isolated", []), strict=True) if i]
    if d.get("status") == "unknown" or not isolated:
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


def roc_curve(records, *, deadline: float = 1.0, thresholds=None) -> dict:
    """(threshold, false-alarm rate, detection rate) from the stored residuals."""
    ok = _ok(records)
    nominal = [r for r in ok if r.get("fault") is None]
    faulty = [r for r in ok if r.get("fault") is not None]
    peaks_nominal = [
        float(np.nanmax(np.abs(r["residual"]))) if r["residual"] else 0.0 for r in nominal
    ]
    before, within = [], []
    for r in faulty:
        t, res = np.asarray(r["residual_time"]), np.abs(np.asarray(r["residual"], dtype=float))
        onset = r["fault"]["start"]
        pre = res[t < onset]
        post = res[(t >= onset) & (t <= onset + deadline)]
        before.append(float(np.nanmax(pre)) if len(pre) and np.isfinite(pre).any() else 0.0)
        within.append(float(np.nanmax(post)) if len(post) and np.isfinite(post).any() else 0.0)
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
    }


#: The record keys each method's metrics read: (diagnosis, residual).
METHODS = {
    "energy": ("diagnosis", "residual"),
    "observer": ("observer_diagnosis", "observer_residual"),
}


def method_view(records, method: str) -> list:
    """``records`` as the metrics read them for ``method``: ``"energy"`` (the energy
    monitor's diagnosis and |r_E|), ``"observer"`` (the momentum observer's diagnosis
    and its normalized residual max_i |r_i|/th_i, so that the ROC sweeps a factor on the
    per-joint thresholds) or ``"combined"`` (an alarm when either detects, the
    observer's isolation where it isolated, else the energy monitor's; the ROC sweeps a
    common factor on both thresholds, r_E/th)."""
    if method not in (*METHODS, "combined"):
        raise ValueError(f"method must be one of {sorted([*METHODS, 'combined'])}, got {method!r}")
    if method == "combined":
        return [_combined(r) for r in records]
    diagnosis, residual = METHODS[method]
    if method == "energy":
        return list(records)
    out = []
    for r in records:
        if r.get("status") == "ok" and diagnosis not in r:
            raise ValueError(
                f"record {r.get('index')} has no {diagnosis!r} (run without "
                "the observer: monitor.observe)"
            )
        out.append(
            {
                **r,
                "diagnosis": r.get(diagnosis),
                "residual": r.get(residual, []),
                "threshold": [1.0] * len(r.get(residual, [])),
            }
        )
    return out


def _finite(t) -> bool:
    return t is not None and math.isfinite(t)


def _combined(record) -> dict:
    """Both monitors on one run: the alarm of whichever detects first, the isolation of
    the observer where it isolated, else the energy monitor's."""
    if record.get("status") != "ok":
        return record
    if "observer_diagnosis" not in record:
        raise ValueError(
            f"record {record.get('index')} has no 'observer_diagnosis' (run "
            "without the observer: monitor.observe)"
        )
    energy, observer = record["diagnosis"], record["observer_diagnosis"]
    detected = [d for d in (observer, energy) if _finite(d.get("detection_time"))]
    if any(observer.get("isolated", [])) or not detected:
        chosen = observer
    else:  # the energy monitor's conclusion where it detected, else the observer's
        chosen = energy if energy in detected else observer
    times = [d["detection_time"] for d in detected]
    diagnosis = dict(chosen, detection_time=min(times) if times else None)
    if not times:
        diagnosis["status"] = "no fault"
    # the ROC of "either alarms": each residual over its own threshold, the larger
    r_e = np.abs(np.asarray(record["residual"], dtype=float))
    th_e = np.asarray(record.get("threshold", [1.0] * len(r_e)), dtype=float)
    r_o = np.asarray(record["observer_residual"], dtype=float)
    margin = np.fmax(r_e / np.where(th_e > 0, th_e, 1.0), r_o)
    return {
        **record,
        "diagnosis": diagnosis,
        "residual": margin.tolist(),
        "threshold": [1.0] * len(margin),
    }


def compute_metrics(
    records,
    *,
    deadline: float = 1.0,
    magnitude_bins=None,
    thresholds=None,
    method: str = "energy",
) -> dict:
    """The metrics of the module docstring over ``records`` (failed runs are counted and
    left out of the rates), for ``method`` (see :func:`method_view`)."""
    records = method_view(records, method)
    ok = _ok(records)
    nominal = [r for r in ok if r.get("fault") is None]
    faulty = [r for r in ok if r.get("fault") is not None]
    alarms_nominal = sum(_detection(r) is not None for r in nominal)
    fault_free_hours = sum(r["duration"] for r in nominal) / 3600.0
    false_alarms = alarms_nominal
    for r in faulty:
        fault_free_hours += r["fault"]["start"] / 3600.0
        t_d = _detection(r)
        if t_d is not None and t_d < r["fault"]["start"]:
            false_alarms += 1
    delays, identification, groups = [], [], defaultdict(list)
    confusion = defaultdict(Counter)
    isolated_right = detected_after = 0
    for r in faulty:
        f = r["fault"]
        t_d = _detection(r)
        hit = t_d is not None and f["start"] <= t_d <= f["start"] + deadline
        if t_d is not None and t_d >= f["start"]:
            delays.append(t_d - f["start"])
            detected_after += 1
        label = confusion_label(r)
        confusion[f["label"]][label] += 1
        if label == f["label"]:
            isolated_right += 1
            k = dict(zip(r["diagnosis"]["labels"], r["diagnosis"]["magnitude"], strict=True))
            identification.append(abs(k[label] - f["magnitude"]) / f["magnitude"])
        groups[("kind", f["kind"])].append(hit)
        groups[("actuator", f["actuator"])].append(hit)
        groups[("magnitude", _bin(f["magnitude"], magnitude_bins))].append(hit)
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
    return {
        "runs": len(records),
        "failed": len(records) - len(ok),
        "nominal_runs": len(nominal),
        "faulty_runs": len(faulty),
        "deadline": deadline,
        "false_alarm_rate": alarms_nominal / len(nominal) if nominal else None,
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
        "roc": roc_curve(records, deadline=deadline, thresholds=thresholds),
        "errors": [
            {"index": r.get("index"), "error": r.get("error")}
            for r in records
            if r.get("status") != "ok"
        ],
    }


def _bin(magnitude, bins) -> str:
    if bins is None:
        return f"{magnitude:.3g}"
    edges = np.asarray(bins, dtype=float)
    k = int(np.searchsorted(edges, magnitude, side="right"))
    lo = edges[k - 1] if k > 0 else -math.inf
    hi = edges[k] if k < len(edges) else math.inf
    return f"[{lo:g}, {hi:g})"


def metrics_markdown(m: dict, *, title: str = "Campaign metrics") -> str:
    """A report of :func:`compute_metrics`'s result."""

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
        f"| false-alarm rate (nominal runs with an alarm) | {pct(m['false_alarm_rate'])} |",
        f"| false alarms per hour of fault-free operation | {per_hour} |",
        f"| detection rate within {m['deadline']:g} s | {pct(m['detection_rate'])} |",
        f"| missed-detection rate | {pct(m['missed_detection_rate'])} |",
        f"| detection delay, median / 95th percentile | {sec(m['delay_median'])} / "
        f"{sec(m['delay_p95'])} |",
        f"| isolation accuracy (right joint and kind) | {pct(m['isolation_accuracy'])} |",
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
        columns = sorted({c for row in m["confusion"].values() for c in row})
        lines += [
            "Isolation (rows: true pattern; columns: the monitor's conclusion):",
            "",
            "| true \\ concluded | " + " | ".join(columns) + " |",
            "|---|" + "---|" * len(columns),
        ]
        for true, row in m["confusion"].items():
            lines.append(f"| {true} | " + " | ".join(str(row.get(c, 0)) for c in columns) + " |")
        lines.append("")
    if m["errors"]:
        lines += ["Failed runs:", ""] + [f"- run {e['index']}: {e['error']}" for e in m["errors"]]
    return "\n".join(lines) + "\n"
