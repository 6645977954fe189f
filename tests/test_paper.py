"""Acceptance: `drake-fdi paper` reproduces the paper's claims (and past them)."""

import json

import pytest

from drake_fdi.cli import main
from drake_fdi.paper import PAPER_LABELS as LABELS
from drake_fdi.paper import fault_spec


@pytest.fixture(scope="module")
def paper_out(tmp_path_factory):
    out = tmp_path_factory.mktemp("paper")
    assert main(["paper", "--out", str(out), "--quiet"]) == 0
    return out, json.loads((out / "results.json").read_text())


def test_files_are_written(paper_out):
    out, _ = paper_out
    for name in ["fig1_joints.png", "fig2_resistance_j1.png", "fig3_efficiency_j2.png"]:
        assert (out / name).read_bytes()[:4] == b"\x89PNG"
    table = (out / "table1.md").read_text()
    assert "The paper (Table I)" in table and "**0.9421**" in table


def test_single_faults_isolated_and_identified(paper_out):
    _, results = paper_out
    assert [e["faults"][0]["label"] for e in results["single"]] == list(LABELS)
    for entry in results["single"]:
        label = entry["faults"][0]["label"]
        assert 10.0 <= entry["detection_time"] < 11.0
        assert entry["correlation"][label] >= 0.95
        assert entry["isolated"] == [label] and entry["status"] == "isolated"
        assert entry["identification_error"][label] < 0.05


def test_pairs_isolated_and_identified(paper_out):
    _, results = paper_out
    for entry in results["pairs"]:
        truth = sorted(f["label"] for f in entry["faults"])
        assert sorted(entry["isolated"]) == truth, entry
        assert entry["status"] == "isolated"
        for label in truth:
            assert entry["identification_error"][label] < 0.05
        assert set(entry["magnitude"]) == set(truth)


def test_results_schema(paper_out):
    _, results = paper_out
    entry = results["pairs"][0]
    assert set(entry) >= {
        "faults",
        "detection_time",
        "correlation",
        "isolated",
        "magnitude",
        "status",
    }
    assert set(entry["correlation"]) == set(LABELS)
    assert len(results["max_control_torque"]) == 2


def test_fault_spec_rejects_unknown_labels():
    with pytest.raises(ValueError, match="label must be one of"):
        fault_spec("J1-f7", [1.0, 1.0])
