"""The paper's Section IV: its constants, and the reproduction of Figs. 1–3 and Table I
(``drake-fdi paper``).

The experiments: the 2-link arm tracks its 20 s trajectory; faults start at 10 s. Four
single faults (increased resistance of 10 % of the run's maximal control torque of that
joint, loss of efficiency of 5 %) on each joint, and the four cross-joint pairs of the
paper's Table I. Each run is a Scenario, simulated by
:func:`~drake_fdi.runs.simulate_scenarios` in worker processes (Drake objects do not
pickle: the scenarios travel as YAML). This module imports Drake only when
it runs something, so that the command line reads its constants quickly.
"""

from __future__ import annotations

import json
import time
from collections.abc import Callable
from pathlib import Path

import numpy as np

from drake_fdi.arm import PAPER_DURATION, PAPER_FAULT_START, PAPER_HORIZON

__all__ = [
    "EFFICIENCY_LOSS",
    "PAIRS",
    "PAPER_DURATION",
    "PAPER_FAULT_START",
    "PAPER_HORIZON",
    "PAPER_LABELS",
    "PAPER_TABLE_I",
    "RESISTANCE_SHARE",
    "SINGLE",
    "fault_spec",
    "reproduce",
    "scenario",
]

#: The arm's patterns in the paper's Table I order (f1: increased resistance, eq. 11;
#: f2: loss of efficiency, eq. 12).
PAPER_LABELS = ("J1-f1", "J1-f2", "J2-f1", "J2-f2")
SINGLE = (("J1-f1",), ("J1-f2",), ("J2-f1",), ("J2-f2",))
PAIRS = (("J1-f1", "J2-f1"), ("J1-f2", "J2-f2"), ("J1-f1", "J2-f2"), ("J1-f2", "J2-f1"))

#: The paper's Table I: correlations for the pairs above, in PAPER_LABELS order.
PAPER_TABLE_I = (
    (0.5630, 0.0208, 0.9421, 0.0694),
    (0.1117, 0.9847, 0.0382, 0.5299),
    (0.9310, 0.0681, 0.1119, 0.3607),
    (0.1205, 0.6070, 0.7976, 0.2253),
)

#: Paper magnitudes: resistance = this share of the run's max control torque, and the
#: lost fraction of a loss of efficiency.
RESISTANCE_SHARE = 0.10
EFFICIENCY_LOSS = 0.05


def fault_spec(label: str, max_torque) -> dict:
    """Plain data of the paper's fault ``label`` (e.g. "J2-f1") starting at 10 s.

    Args:
        label: one of :data:`PAPER_LABELS` (ValueError otherwise).
        max_torque: the nominal run's largest |u| per actuator (N m); a resistance (f1)
            is :data:`RESISTANCE_SHARE` × that of its joint (unused for an f2, a loss of
            efficiency of :data:`EFFICIENCY_LOSS`).
    """
    if label not in PAPER_LABELS:
        raise ValueError(f"label must be one of {PAPER_LABELS}, got {label!r}")
    actuator = int(label[1]) - 1
    if label.endswith("f1"):
        return dict(
            kind="resistance",
            actuator=actuator,
            start=PAPER_FAULT_START,
            magnitude=float(RESISTANCE_SHARE * max_torque[actuator]),
        )
    return dict(
        kind="efficiency", actuator=actuator, start=PAPER_FAULT_START, fraction=EFFICIENCY_LOSS
    )


def summarize(result, labels_true, magnitudes_true) -> dict:
    """The results.json entry of one run, from its diagnosis."""
    d = result.diagnosis
    out = {
        "faults": [
            {"label": lab, "magnitude": float(k)}
            for lab, k in zip(labels_true, magnitudes_true, strict=True)
        ],
        "detection_time": d.detection_time,
        "correlation": dict(zip(d.labels, d.correlation, strict=True)),
        "isolated": list(d.isolated_faults),
        "magnitude": d.isolated_faults,
        "status": d.status.label,
    }
    out["identification_error"] = {
        lab: abs(out["magnitude"].get(lab, 0.0) - k) / k
        for lab, k in zip(labels_true, magnitudes_true, strict=True)
    }
    return out


def table_markdown(pairs: list[dict]) -> str:
    """Our Table I beside the paper's (active patterns in bold)."""
    head = "| faults | " + " | ".join(PAPER_LABELS) + " |\n|---|" + "---|" * len(PAPER_LABELS)
    head += "\n"

    def row(name, values, active):
        cells = [
            f"**{v:.4f}**" if lab in active else f"{v:.4f}"
            for lab, v in zip(PAPER_LABELS, values, strict=True)
        ]
        return f"| {name} | " + " | ".join(cells) + " |\n"

    ours = paper = ""
    for entry, reference in zip(pairs, PAPER_TABLE_I, strict=True):
        active = [f["label"] for f in entry["faults"]]
        name = " + ".join(active)
        ours += row(name, [entry["correlation"][lab] for lab in PAPER_LABELS], active)
        paper += row(name, reference, active)
    text = "# Table I — correlation coefficients σ (eq. 23) for two simultaneous faults\n\n"
    text += "f1: increased resistance (eq. 11), f2: loss of efficiency (eq. 12); "
    text += "active faults in bold.\n\n"
    text += "## drake_fdi (residual and pattern increments over the isolation horizon)\n\n"
    text += head + ours
    text += "\n## The paper (Table I)\n\n" + head + paper
    text += "\n## drake_fdi isolation and identification\n\n"
    text += "| faults | isolated | identified magnitudes (true) | status |\n|---|---|---|---|\n"
    for entry in pairs:
        truth = {f["label"]: f["magnitude"] for f in entry["faults"]}
        ks = ", ".join(
            f"{lab} {k:.4g} ({truth.get(lab, 0):.4g})" for lab, k in entry["magnitude"].items()
        )
        text += (
            f"| {' + '.join(truth)} | {', '.join(entry['isolated']) or '—'} | {ks} | "
            f"{entry['status']} |\n"
        )
    return text


def reproduce(
    out: Path, *, processes: int = 2, progress: Callable[[str], None] | None = None
) -> dict:
    """Runs the paper's experiments and writes figures, table1.md and results.json.

    The files appear in ``out`` together when all runs are done, listed in
    ``out/manifest.json`` (see :mod:`drake_fdi._outputs`); a failed or killed run leaves
    ``out`` as it was. Returns the results dict (as written to ``out/results.json``).

    Args:
        out: the output folder (str or Path), checked before any simulation.
        processes: the worker processes of the 8 fault runs (below 1 counts as 1); the
            nominal run goes first, in this process.
        progress: called with a one-line message at each step (the nominal run, each
            run done, the end); None: silent.
    """
    from drake_fdi._outputs import OutputFolder

    with OutputFolder(out, flag="out") as folder:  # checked before any simulation
        summary = _reproduce(folder, processes=processes, progress=progress)
        folder.commit(command="drake-fdi paper")
    return summary


def scenario(faults=()):
    """The paper's run as a Scenario: the arm, its trajectory and PID, ``faults``, the
    isolation horizon of 9.5 s.

    Args:
        faults: the fault objects (:mod:`drake_fdi.faults`) to inject, an iterable;
            empty: the nominal run.
    """
    from drake_fdi.config import IsolatorConfig, MonitorConfig
    from drake_fdi.scenario import Scenario

    monitor = MonitorConfig(isolator=IsolatorConfig(horizon=PAPER_HORIZON))
    return Scenario(duration=PAPER_DURATION, faults=list(faults), monitor=monitor)


def _reproduce(folder, *, processes, progress) -> dict:
    from drake_fdi.faults import make_fault
    from drake_fdi.plotting import plot_joints, plot_residual
    from drake_fdi.runs import simulate_scenarios
    from drake_fdi.scenario import simulate_scenario

    out = folder.path
    start = time.perf_counter()
    say = progress or (lambda message: None)

    def elapsed():
        return time.perf_counter() - start

    say("nominal run (max control torque)")
    nominal = simulate_scenario(scenario())
    max_torque = np.abs(nominal["commanded_actuation"]).max(axis=0)
    plot_joints(nominal, folder.file("fig1_joints.png"), title="Fig. 1 — joint motion (no fault)")
    say(f"nominal done ({elapsed():.1f} s); max |u| = {np.round(max_torque, 2).tolist()} N m")

    cases = [*SINGLE, *PAIRS]
    specs = {case: [fault_spec(lab, max_torque) for lab in case] for case in cases}

    def report(done, total, index):
        say(f"{done}/{total} runs done ({' + '.join(cases[index])}, {elapsed():.1f} s)")

    runs = simulate_scenarios(
        [scenario(make_fault(**spec) for spec in specs[case]) for case in cases],
        workers=max(1, processes),
        progress=report,
    )
    results = dict(zip(cases, runs, strict=True))

    def magnitudes(case):
        return [s.get("magnitude", s.get("fraction")) for s in specs[case]]

    summary = {
        "single": [summarize(results[c], c, magnitudes(c)) for c in SINGLE],
        "pairs": [summarize(results[c], c, magnitudes(c)) for c in PAIRS],
        "max_control_torque": max_torque.tolist(),
    }
    plot_residual(
        results[("J1-f1",)],
        folder.file("fig2_resistance_j1.png"),
        title="Fig. 2 — increased motion resistance (f1) in joint 1",
    )
    plot_residual(
        results[("J2-f2",)],
        folder.file("fig3_efficiency_j2.png"),
        title="Fig. 3 — loss of efficiency (f2) in joint 2",
    )
    folder.file("table1.md").write_text(table_markdown(summary["pairs"]), encoding="utf-8")
    summary["run_time_s"] = elapsed()
    folder.file("results.json").write_text(json.dumps(summary, indent=2) + "\n", encoding="utf-8")
    say(f"done in {summary['run_time_s']:.1f} s; wrote {out}")
    return summary
