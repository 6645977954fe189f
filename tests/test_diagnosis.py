"""Diagnosis: what the monitor concludes, as plain data."""

import pytest

from drake_fdi.diagnosis import Diagnosis, Status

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
