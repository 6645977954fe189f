"""The metrics of run records with known answers (pure numpy, no simulation)."""

import dataclasses

import numpy as np
import pytest

from drake_fdi.campaign.records import FaultRecord, RunRecord
from drake_fdi.diagnosis import Diagnosis, Status
from drake_fdi.metrics import (
    MethodView,
    compute_metrics,
    confusion_label,
    method_view,
    metrics_markdown,
    roc_curve,
)

LABELS = ("J1-f1", "J1-f2", "J2-f1", "J2-f2")


def diagnosis(detection=None, isolated=(), magnitude=None, status=Status.ISOLATED):
    return Diagnosis(
        detection_time=detection,
        status=status,
        labels=LABELS,
        isolated=tuple(lab in isolated for lab in LABELS),
        magnitude=tuple(magnitude if lab in isolated else 0.0 for lab in LABELS),
    )


def record(
    fault=None,
    detection=None,
    isolated=(),
    magnitude=None,
    residual_peak=0.0,
    status=Status.ISOLATED,
    index=0,
    **changes,
):
    t = np.arange(0.0, 20.0 + 1e-9, 0.25)
    r = np.zeros_like(t)
    if fault is None:
        r[40] = residual_peak
    else:
        r[t >= fault.start] = residual_peak
    made = RunRecord(
        index=index,
        status="ok",
        campaign="c0ffee",
        duration=20.0,
        seed=1,
        fault=fault,
        diagnosis=diagnosis(detection, isolated, magnitude, status),
        residual_time=tuple(t),
        residual=tuple(r),
        threshold=(1.0,) * len(t),
    )
    return dataclasses.replace(made, **changes)


def fault(label, start, size):
    return FaultRecord(
        kind="efficiency", actuator=int(label[1]) - 1, start=start, size=size, label=label
    )


def failed(index, error="RuntimeError: boom"):
    return RunRecord(index=index, status="failed", campaign="c0ffee", error=error)


def test_metrics_on_synthetic_records():
    records = [
        record(residual_peak=0.5),  # nominal, quiet
        record(residual_peak=2.0, detection=10.0, isolated=()),  # nominal false alarm
        record(residual_peak=0.2),
        record(residual_peak=0.3),
        record(fault("J1-f2", 5.0, 0.05), 5.1, ("J1-f2",), 0.06, residual_peak=3.0),
        record(fault("J2-f2", 8.0, 0.05), 8.5, ("J1-f2",), 0.05, residual_peak=1.5),
        record(fault("J2-f2", 8.0, 0.05), 10.0, ("J2-f2",), 0.04, residual_peak=1.2),  # late
        record(fault("J2-f2", 8.0, 0.05), None, residual_peak=0.4),  # missed
        failed(9),
    ]
    m = compute_metrics(records, deadline=1.0)
    assert (m["runs"], m["failed"], m["nominal_runs"], m["faulty_runs"]) == (9, 1, 4, 4)
    assert m["false_alarm_rate"] == 0.25 and m["nominal_alarms"] == 1
    assert m["false_alarm_rate_upper_95"] == pytest.approx(0.7514, abs=1e-4)  # 1 of 4
    assert "| 25.0 % (1 of 4; 95 % upper bound 75.1 %) |" in metrics_markdown(m)
    hours = (4 * 20.0 + 5.0 + 8.0 * 3) / 3600
    assert m["false_alarms_per_hour"] == pytest.approx(1 / hours)
    assert m["detection_rate"] == 0.5  # two of four within 1 s
    assert m["delays"] == pytest.approx([0.1, 0.5, 2.0])
    assert m["delay_median"] == pytest.approx(0.5)
    assert m["delay_p95"] == pytest.approx(np.quantile([0.1, 0.5, 2.0], 0.95))
    assert m["isolation_accuracy"] == pytest.approx(2 / 3)
    assert m["confusion"] == {
        "J1-f2": {"J1-f2": 1},
        "J2-f2": {"J1-f2": 1, "J2-f2": 1, "not detected": 1},
    }
    assert m["identification_error"]["median"] == pytest.approx(0.2)  # |0.06 - 0.05|/0.05, 0.2
    by_actuator = m["detection_by"]["actuator"]
    assert by_actuator["0 (J1)"] == {
        "runs": 1,
        "detection_rate": 1.0,
        "missed_detection_rate": 0.0,
    }
    assert by_actuator["1 (J2)"]["runs"] == 3
    assert by_actuator["1 (J2)"]["detection_rate"] == pytest.approx(1 / 3)
    roc = roc_curve(records, deadline=1.0, thresholds=[0.1, 1.0, 2.5])
    assert roc["false_alarm_rate"] == [1.0, 0.25, 0.0]
    assert roc["detection_rate"] == [1.0, 0.75, 0.25]
    assert roc["incomplete_runs"] == [] and m["incomplete_runs"] == []
    assert m["errors"] == [{"index": 9, "error": "RuntimeError: boom"}]
    assert confusion_label(record(fault("J1-f1", 5.0, 1.0), 4.0)) == "false alarm"
    # the same records as plain dicts (their JSON) give the same metrics
    assert compute_metrics([r.to_dict() for r in records], deadline=1.0) == m


def observed(base, detection, isolated, margin):
    return dataclasses.replace(
        base,
        observer_diagnosis=dataclasses.replace(
            base.diagnosis, detection_time=detection, isolated=isolated
        ),
        observer_margin=tuple(margin),
    )


def test_observer_metrics_read_the_observer_fields():
    energy = record(fault("J1-f2", 5.0, 0.05), 5.1, ("J1-f2",), 0.05, residual_peak=3.0)
    seen = observed(energy, 5.02, (False, False, True, False), [0.0] * 20 + [2.0] * 61)
    nominal = dataclasses.replace(
        record(residual_peak=0.5),
        observer_diagnosis=Diagnosis(),
        observer_margin=(0.5,) * 81,
    )
    m = compute_metrics([seen, nominal], method="observer")
    assert m["delays"] == pytest.approx([0.02])
    assert m["confusion"] == {"J1-f2": {"J2-f1": 1}} and m["isolation_accuracy"] == 0.0
    views = method_view([seen, nominal], "observer")
    assert all(isinstance(v, MethodView) for v in views)
    assert views[0].diagnosis.detection_time == 5.02
    roc = roc_curve(views, thresholds=[0.4, 1.0, 3.0])
    assert roc["false_alarm_rate"] == [1.0, 0.0, 0.0]
    assert roc["detection_rate"] == [1.0, 1.0, 0.0]
    assert compute_metrics([seen, nominal])["confusion"] == {"J1-f2": {"J1-f2": 1}}
    both = compute_metrics([seen, nominal], method="combined")
    assert both["delays"] == pytest.approx([0.02])  # the first alarm
    assert both["confusion"] == {"J1-f2": {"J2-f1": 1}}  # the observer's isolation
    assert both["false_alarm_rate"] == 0.0
    # only the observer alarms, without isolating: the run is detected, its fault unknown
    quiet = record(fault("J2-f2", 5.0, 0.05), None, (), status=Status.NO_FAULT)
    alone = dataclasses.replace(
        quiet,
        observer_diagnosis=dataclasses.replace(
            quiet.diagnosis, detection_time=5.3, status=Status.UNKNOWN
        ),
        observer_margin=(0.0,) * 20 + (2.0,) * 61,
    )
    lone = compute_metrics([alone, nominal], method="combined")
    assert lone["detection_rate"] == 1.0 and lone["delays"] == pytest.approx([0.3])
    assert lone["confusion"] == {"J2-f2": {"unknown": 1}}
    with pytest.raises(ValueError, match=r"^record 0 has no 'observer_diagnosis'"):
        compute_metrics([energy], method="observer")
    with pytest.raises(ValueError, match="method must be one of"):
        compute_metrics([energy], method="kalman")
    with pytest.raises(TypeError, match="records must be a list of RunRecords, got RunRecord"):
        compute_metrics(energy)


def test_incomplete_residuals_are_left_out_of_the_roc_and_counted():
    good = record(fault("J1-f2", 5.0, 0.05), 5.1, ("J1-f2",), 0.05, residual_peak=3.0, index=1)
    nan = dataclasses.replace(
        record(residual_peak=0.5, index=2), residual=(float("nan"),) + (0.0,) * 80
    )
    short = record(residual_peak=9.0, index=3)
    short = dataclasses.replace(
        short,
        residual_time=short.residual_time[:40],
        residual=short.residual[:40],
        threshold=short.threshold[:40],
    )
    m = compute_metrics([good, nan, short], thresholds=[1.0])
    assert m["incomplete_runs"] == [2, 3] and m["roc"]["incomplete_runs"] == [2, 3]
    assert m["roc"]["nominal_runs"] == 0 and m["roc"]["faulty_runs"] == 1
    assert m["nominal_runs"] == 2  # still counted as runs, and in the alarm rates
    text = metrics_markdown(m)
    assert (
        "Left out of the ROC: 2 run(s) whose stored residual is incomplete (a NaN, or "
        "shorter than the run): 2, 3." in text
    )


def test_report_says_no_detection_and_lists_failed_runs(tmp_path):
    from drake_fdi.plotting import plot_delays

    records = [record(fault("J1-f2", 5.0, 0.05), None), record(index=1), failed(2)]
    m = compute_metrics(records)
    assert m["delays"] == []
    text = metrics_markdown(m)
    assert (
        "No detection: none of the 1 faulty runs was detected after its onset, so there "
        "are no detection delays (delays.png is empty)." in text
    )
    failures = (
        "Failed runs (1; rerunning the campaign retries them):\n\n- run 2: RuntimeError: boom"
    )
    assert failures in text
    figure = plot_delays(m, tmp_path / "delays.png")
    texts = [t.get_text() for t in figure.axes[0].texts]
    assert texts == ["no detection: none of the 1 faulty runs was detected after its onset"]
    assert (tmp_path / "delays.png").stat().st_size > 1000
    detected = compute_metrics([record(fault("J1-f2", 5.0, 0.05), 5.2, ("J1-f2",), 0.05)])
    assert len(plot_delays(detected).axes[0].texts) == 0
    assert "No detection" not in metrics_markdown(detected)


def test_the_false_alarm_rate_comes_with_its_clopper_pearson_bound():
    from drake_fdi.metrics import clopper_pearson_upper

    # 0 alarms in n runs: 1 - 0.05 ** (1 / n), the "rule of three" ~3/n
    assert clopper_pearson_upper(0, 100) == pytest.approx(1 - 0.05 ** (1 / 100), rel=1e-9)
    assert clopper_pearson_upper(0, 96) == pytest.approx(0.0307, abs=1e-4)
    # 2 of 96 (the noisy profile's observer): the binomial tail at the bound is 5 %
    from scipy.stats import binom

    p = clopper_pearson_upper(2, 96)
    assert binom.cdf(2, 96, p) == pytest.approx(0.05, rel=1e-6)
    assert clopper_pearson_upper(5, 5) == 1.0
    with pytest.raises(ValueError, match=r"alarms and runs must be integers with 0 <= alarms"):
        clopper_pearson_upper(3, 2)


def test_figures_put_right_verdicts_on_the_diagonal_and_mark_the_deadline(recwarn):
    from matplotlib.colors import to_rgba

    from drake_fdi.metrics import confusion_columns
    from drake_fdi.plotting import plot_confusion, plot_delays, plot_identification

    records = [
        record(fault("J2-f2", 8.0, 0.05), 8.1, ("J2-f2",), 0.05, index=0),
        record(fault("J2-f2", 8.0, 0.05), 8.2, ("J2-f2",), 0.05, index=1),
        record(fault("J2-f2", 8.0, 0.05), 8.3, ("J2-f2",), 0.05, index=2),
        record(fault("J2-f1", 8.0, 1.0), 8.4, ("J2-f1",), 1.0, index=3),
        record(fault("J2-f1", 8.0, 1.0), 8.4, ("J1-f1",), 1.0, index=4),
        record(fault("J1-f2", 5.0, 0.05), None, index=5),
        record(fault("J1-f2", 5.0, 0.05), 5.5, status=Status.UNKNOWN, index=6),
    ]
    m = compute_metrics(records, deadline=1.0)
    rows = list(m["confusion"])
    assert rows == ["J1-f2", "J2-f1", "J2-f2"]
    # alphabetically "J1-f1" < "J1-f2" put every right verdict off the diagonal
    assert confusion_columns(m["confusion"]) == [*rows, "J1-f1", "unknown", "not detected"]
    assert "| true \\ concluded | J1-f2 | J2-f1 | J2-f2 | J1-f1 | unknown | not detected |" in (
        metrics_markdown(m)
    )
    ax = plot_confusion(m).axes[0]
    assert [t.get_text() for t in ax.get_xticklabels()][:3] == rows
    cells = {(round(t.get_position()[1]), round(t.get_position()[0])): t for t in ax.texts}
    assert cells[(2, 2)].get_text() == "3"  # J2-f2 right three times, on the diagonal
    assert to_rgba(cells[(2, 2)].get_color()) == to_rgba("white")  # the darkest cell
    assert to_rgba(cells[(0, 0)].get_color()) == to_rgba("black")
    ax = plot_delays(m).axes[0]
    deadline = [line for line in ax.get_lines() if line.get_label() == "deadline 1000 ms"]
    assert len(deadline) == 1 and deadline[0].get_xdata()[0] == pytest.approx(1000.0)
    assert ax.get_xlabel() == "detection delay after the onset (ms)"
    t = np.linspace(0.0, 10.0, 1001)
    ax = plot_identification(t, {"prior": np.sin(t)}, block=2.0).axes[0]
    labels = [text.get_text() for text in ax.get_legend().get_texts()]
    assert labels[0] == (
        "grey / white: the cross-validation's 2 s blocks, each fold held out in turn"
    )
    assert not [w for w in recwarn if "layout" in str(w.message).lower()]


def test_a_nine_joint_figure_is_laid_out_without_a_warning(recwarn, tmp_path):
    from drake_fdi.plotting import plot_joints, plot_residual
    from drake_fdi.results import SimulationResult

    t = np.linspace(0.0, 2.0, 201)
    q = np.sin(np.outer(t, np.arange(1, 10)))
    names = [f"a_rather_long_joint_name_{j}" for j in range(9)]
    result = SimulationResult(
        time=t,
        data={
            "q": q,
            "v": q,
            "q_desired": q,
            "v_desired": q,
            "residual": np.zeros((t.size, 1)),
            "threshold": np.ones((t.size, 1)),
        },
        metadata={"position_names": names},
    )
    from matplotlib.layout_engine import ConstrainedLayoutEngine

    for plot in (plot_joints, plot_residual):
        figure = plot(result, tmp_path / f"{plot.__name__}.png")
        # laid out by constrained layout: tight_layout warned on a 9-joint robot
        assert isinstance(figure.get_layout_engine(), ConstrainedLayoutEngine), plot.__name__
    assert (tmp_path / "plot_joints.png").stat().st_size > 1000
    assert not [w for w in recwarn if "layout" in str(w.message).lower()]
    invalid = SimulationResult(  # analyze --skip-invalid on an all-NaN log
        time=t,
        data={
            "q": q,
            "v": q,
            "residual": np.full((t.size, 1), np.nan),
            "threshold": np.full((t.size, 1), np.nan),
        },
        metadata={"position_names": names},
    )
    plot_residual(invalid, tmp_path / "invalid.png")  # was: Axis limits cannot be NaN or Inf
    assert (tmp_path / "invalid.png").stat().st_size > 1000
    labels = plot_identification_labels(t)
    assert labels == ["prior: no valid sample"]


def plot_identification_labels(t):
    from drake_fdi.plotting import plot_identification

    ax = plot_identification(t, {"prior": np.full(t.shape, np.nan)}, block=5.0).axes[0]
    return [text.get_text() for text in ax.get_legend().get_texts()]  # no grey block in 2 s
