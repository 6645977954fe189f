"""Diagnosis: what the monitor concludes, as plain data."""

import pytest

from drake_fdi.diagnosis import Diagnosis, Status, combine_diagnoses

LABELS = ("J1-f1", "J1-f2", "J2-f1", "J2-f2")


def test_a_run_without_a_detection_has_no_isolated_or_best_fit_faults():
    d = Diagnosis(status=Status.NO_FAULT, horizon=2.0, labels=LABELS)
    assert d.isolated_faults == {} and d.best_fit_faults == {}
    back = Diagnosis.from_dict(d.to_dict())  # as a campaign record holds it
    assert back == d and back.isolated_faults == {} and back.summary() == "no fault detected"


def test_isolated_and_best_fit_faults_name_their_magnitudes():
    d = Diagnosis(
        detection_time=10.002,
        status=Status.ISOLATED,
        horizon=2.0,
        labels=LABELS,
        correlation=(0.99, 0.1, 0.0, 0.2),
        isolated=(True, False, False, False),
        magnitude=(10.1, 0.0, 0.0, 0.0),
        best_fit=(10.0, 0.0, 0.0, 0.001),
        fit_quality=0.999,
    )
    assert d.isolated_faults == {"J1-f1": 10.1}
    assert d.best_fit_faults == {"J1-f1": 10.0, "J2-f2": 0.001}
    assert "isolated: J1-f1 (J1: increased resistance, K = 10.1)" in d.summary()
    assert Diagnosis.from_dict(d.to_dict()) == d


def test_status_labels_round_trip():
    for status in Status:
        assert Status[status.label.upper().replace(" ", "_")] is status
    with pytest.raises(KeyError):
        Diagnosis.from_dict({"status": "broken"})


def verdict(t, isolated=None, status=Status.ISOLATED):
    """A diagnosis detected at ``t`` (None: not detected) isolating {label: K}."""
    isolated = isolated or {}
    return Diagnosis(
        detection_time=t,
        status=Status.NO_FAULT if t is None else status,
        horizon=2.0,
        labels=LABELS,
        isolated=tuple(lab in isolated for lab in LABELS),
        magnitude=tuple(isolated.get(lab, 0.0) for lab in LABELS),
    )


def test_combined_diagnosis_first_detection_observer_isolation_and_disagreement():
    energy = verdict(10.2, {"J1-f2": 0.05})
    observer = verdict(10.1, {"J2-f2": 0.04})
    both = combine_diagnoses(energy, observer)
    assert both.diagnosis.detection_time == 10.1 and both.detected_by == "observer"
    assert both.isolated_by == "observer" and both.diagnosis.isolated_faults == {"J2-f2": 0.04}
    assert both.disagreement == "energy: J1-f2 (K = 0.05); observer: J2-f2 (K = 0.04)"
    assert both.summary().endswith(
        "[detected by the observer; isolated by the observer] [they disagree: energy: "
        "J1-f2 (K = 0.05); observer: J2-f2 (K = 0.04)]"
    )
    # both isolated, the observer several faults (its residuals coupled by model error):
    # the simpler verdict, the energy monitor's one fault
    coupled = verdict(10.1, {"J1-f2": 0.03, "J2-f2": 0.002})
    simpler = combine_diagnoses(energy, coupled)
    assert simpler.isolated_by == "energy" and simpler.diagnosis.isolated_faults == {"J1-f2": 0.05}
    assert simpler.diagnosis.detection_time == 10.1 and simpler.detected_by == "observer"
    assert simpler.disagreement == (
        "energy: J1-f2 (K = 0.05); observer: J1-f2 (K = 0.03), J2-f2 (K = 0.002)"
    )
    # the observer unknown: the energy monitor's isolation, the earlier detection
    unknown = verdict(10.1, status=Status.UNKNOWN)
    mixed = combine_diagnoses(energy, unknown)
    assert mixed.diagnosis.isolated_faults == {"J1-f2": 0.05} and mixed.isolated_by == "energy"
    assert mixed.diagnosis.detection_time == 10.1 and mixed.disagreement is None
    # only the energy monitor detected, nothing isolated: its own conclusion
    alone = combine_diagnoses(verdict(3.0, status=Status.UNKNOWN), verdict(None))
    assert alone.detected_by == "energy" and alone.isolated_by is None
    assert alone.diagnosis.status == Status.UNKNOWN and alone.diagnosis.detection_time == 3.0
    # neither: no fault
    none = combine_diagnoses(verdict(None), verdict(None))
    assert none.diagnosis.status == Status.NO_FAULT and none.detected_by is None
    assert not none.diagnosis.detected


def test_an_energy_alarm_on_a_motion_the_model_was_not_commissioned_on_is_set_aside():
    """extrapolation_at_detection above 1.2: the observer alone decides, and says why."""
    from dataclasses import replace

    energy = replace(verdict(2.26, {"J1-f2": 0.05}), extrapolation=4.37)
    late = replace(energy, extrapolation_at_detection=1.32)
    assert late.detected_extrapolating and not energy.detected_extrapolating
    within = replace(energy, extrapolation_at_detection=1.2)
    assert not within.detected_extrapolating
    quiet = combine_diagnoses(late, verdict(None))
    assert not quiet.diagnosis.detected and quiet.detected_by is None
    assert quiet.set_aside == (
        "the energy monitor's detection at 2.2600 s, on a motion its model was not "
        "commissioned on (predicted model error 1.32 x the commissioned one)"
    )
    assert quiet.summary() == "no fault detected [set aside: " + quiet.set_aside + "]"
    observed = combine_diagnoses(late, verdict(3.1, {"J2-f2": 0.04}))
    assert observed.detected_by == "observer" and observed.diagnosis.detection_time == 3.1
    assert observed.diagnosis.isolated_faults == {"J2-f2": 0.04}
    assert observed.disagreement is None  # the set-aside verdict is not compared
    # within the commissioned range the rule is the usual one
    kept = combine_diagnoses(within, verdict(None))
    assert kept.detected_by == "energy" and kept.set_aside is None
    assert Diagnosis.from_dict(late.to_dict()) == late


def test_an_unknown_verdict_at_a_bound_says_no_admissible_fault_fits():
    d = Diagnosis(
        detection_time=1.2,
        status=Status.UNKNOWN,
        horizon=2.0,
        labels=LABELS,
        best_fit=(0.0, 1.0, 0.0, 0.15),
        fit_quality=0.31,
        bounds=(float("inf"), 1.0, float("inf"), 1.0),
    )
    assert d.summary() == (
        "fault detected at 1.2000 s; unknown fault: no single actuator fault fits the "
        "residual within the magnitudes its kind admits (best fit: J1-f2 (J1: loss of "
        "efficiency, K = 1 at the bound), J2-f2 (J2: loss of efficiency, K = 0.15); "
        "R² = 0.310): a model mismatch, or a fault of another kind?"
    )
    data = d.to_dict()
    assert data["bounds"] == [None, 1.0, None, 1.0]  # JSON has no inf
    assert Diagnosis.from_dict(data) == d


def test_an_isolated_loss_at_k_one_is_a_complete_power_loss():
    d = Diagnosis(
        detection_time=1.2,
        status=Status.ISOLATED,
        horizon=2.0,
        labels=LABELS,
        isolated=(False, False, False, True),
        magnitude=(0.0, 0.0, 0.0, 1.0),
        bounds=(float("inf"), 1.0, float("inf"), 1.0),
    )
    assert "isolated: J2-f2 (J2: loss of efficiency, K = 1: a complete power loss)" in (d.summary())
    # Without bounds (a record of an earlier release) nothing is said of them.
    older = Diagnosis.from_dict({k: v for k, v in d.to_dict().items() if k != "bounds"})
    assert older.bounds == () and "complete" not in older.summary()


def test_a_monitors_health_record_is_attached_in_one_place():
    d = Diagnosis(detection_time=3.0, status=Status.UNKNOWN, horizon=2.0, labels=LABELS)
    clean = {"interruptions": 0, "invalid_time": 0.0, "live": True, "restarted": 0.0}
    assert d.with_health(clean) is d
    paused = {"interruptions": 2, "invalid_time": 0.05, "live": True, "restarted": 7.5}
    got = d.with_health({**paused, "extrapolation": 1.4, "extrapolation_at_detection": 0.9})
    assert (got.interruptions, got.invalid_time, got.resumed) == (2, 0.05, 7.5)
    assert got.extrapolating and not got.detected_extrapolating
    stopped = d.with_health({**paused, "live": False})
    assert stopped.resumed is None and "monitoring not resumed" in stopped.summary()
