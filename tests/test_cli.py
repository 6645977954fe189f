import re
import subprocess
import sys

import numpy as np
import pytest

from drake_fdi import IncreasedResistance, LossOfEfficiency, Vibration
from drake_fdi.cli import CliError, main, parse_fault


def test_parse_fault_maps_magnitude_per_kind():
    assert parse_fault("resistance:joint=0:magnitude=10") == IncreasedResistance(0, 10.0, 10.0)
    assert parse_fault("efficiency:joint=1:magnitude=0.05:start=3:end=4") == LossOfEfficiency(
        1, 0.05, 3.0, 4.0
    )
    assert parse_fault("vibration:joint=1:magnitude=2:frequency=5:waveform=square") == Vibration(
        1, 2.0, 5.0, 10.0, waveform="square"
    )


@pytest.mark.parametrize(
    "spec, message",
    [
        ("bogus:joint=0", "unknown kind 'bogus'"),
        ("resistance:joint=x:magnitude=1", "joint must be an integer, got 'x'"),
        ("resistance:joint=0:magnitude", "'magnitude' is not FIELD=VALUE"),
        ("resistance:joint=0:magnitude=-3", r"magnitude must be in \(0, 1e\+06\], got -3.0"),
        ("efficiency:joint=0:magnitude=1.5", r"fraction must be in \(0, 1\]"),
        ("vibration:joint=0:magnitude=1", r"needs field\(s\) \['frequency'\]"),
        ("locked:joint=0:colour=red", r"unknown field 'colour' for kind 'locked'"),
        ("resistance:joint=0:magnitude=3:magnitude=4", "magnitude= given twice"),
        ("resistance:joint=0:actuator=1:magnitude=3", r"actuator= given twice \(joint= and"),
        (
            "resistance:joint=5:magnitude=3",
            r"joint must be one of the arm's joints 0 \(J1\), 1 \(J2\), got 5",
        ),
    ],
)
def test_parse_fault_errors_name_the_bad_part(spec, message):
    with pytest.raises(CliError, match=message):
        parse_fault(spec)


def test_malformed_fault_exits_nonzero_with_one_line(capsys, tmp_path):
    status = main(
        ["simulate", "--fault", "resistance:joint=0:magnitude=abc", "--out", str(tmp_path)]
    )
    err = capsys.readouterr().err
    assert status == 2
    assert err.count("\n") == 1
    assert err.startswith("drake-fdi: error: --fault 'resistance:joint=0:magnitude=abc'")
    assert "magnitude must be a number, got 'abc'" in err


@pytest.mark.parametrize(
    "extra, message",
    [
        (["--model-mass-error", "1.5"], r"--model-mass-error must be in \(-1, 1\), got '1.5'"),
        (["--model-mass-error", "-2"], r"--model-mass-error must be in \(-1, 1\), got '-2'"),
        (["--window", "-1"], r"--window must be in \(0, inf\), got '-1'"),
        (["--horizon", "0"], r"--horizon must be in \(0, inf\), got '0'"),
        (["--duration", "abc"], "--duration must be a number, got 'abc'"),
        (["--window", "0.01"], "window must be a positive integer multiple"),
        (["--model-friction-error", "nan"], "--model-friction-error must be finite"),
    ],
)
def test_monitor_options_are_validated(capsys, tmp_path, extra, message):
    status = main(["simulate", "--duration", "1", "--out", str(tmp_path), *extra])
    err = capsys.readouterr().err
    assert status == 2 and err.count("\n") == 1
    assert re.search(message, err), err


def test_out_of_range_joint_is_one_line_error(capsys, tmp_path):
    status = main(
        ["simulate", "--fault", "efficiency:joint=7:magnitude=0.5", "--out", str(tmp_path)]
    )
    err = capsys.readouterr().err
    assert status == 2 and err.count("\n") == 1
    assert err.startswith("drake-fdi: error: --fault 'efficiency:joint=7:magnitude=0.5': ")
    assert "joint must be one of the arm's joints 0 (J1), 1 (J2), got 7" in err


def test_fault_onset_after_the_run_is_rejected_naming_both(capsys, tmp_path):
    status = main(
        [
            "simulate",
            "--fault",
            "resistance:joint=0:magnitude=3:start=30",
            "--duration",
            "20",
            "--out",
            str(tmp_path / "out"),
        ]
    )
    err = capsys.readouterr().err
    assert status == 2 and err.count("\n") == 1
    assert "start=30 s is not before the end of the run (--duration 20 s)" in err
    assert not (tmp_path / "out").exists()  # checked before anything was written


@pytest.mark.sim
def test_parse_errors_do_not_import_drake():
    """A typo is reported before pydrake is imported (~1-2 s saved)."""
    code = (
        "import sys\nfrom drake_fdi.cli import main\n"
        "assert main(['simulate', '--fault', 'bogus', '--out', 'x']) == 2\n"
        "assert main(['simulate', '--window', '-1', '--out', 'x']) == 2\n"
        "print(sorted(m for m in sys.modules if m.startswith('pydrake')))"
    )
    out = subprocess.run(
        [sys.executable, "-c", code], capture_output=True, text=True, check=True
    ).stdout
    assert out.strip() == "[]"


@pytest.mark.sim
def test_fault_free_run_says_isolation_figure_is_not_written(tmp_path, capsys):
    status = main(["simulate", "--duration", "1", "--out", str(tmp_path), "--quiet"])
    captured = capsys.readouterr()
    assert status == 0
    assert "not written: isolation.png (no fault detected)" in captured.out
    assert "no fault detected" in captured.out.splitlines()[-1]
    assert "No artists" not in captured.err and not (tmp_path / "isolation.png").exists()


@pytest.mark.sim
def test_simulate_happy_path_writes_log_and_figure(tmp_path, capsys):
    status = main(
        [
            "simulate",
            "--fault",
            "resistance:joint=0:magnitude=10:start=1",
            "--duration",
            "2",
            "--out",
            str(tmp_path),
        ]
    )
    captured = capsys.readouterr()
    assert status == 0
    assert "simulate: 100%" in captured.err  # progress display
    log = np.load(tmp_path / "log.npz")
    for name in [
        "time",
        "q",
        "v",
        "q_desired",
        "v_desired",
        "commanded_actuation",
        "actuation",
        "fault_actuation",
    ]:
        assert name in log.files
    assert log["time"][-1] == pytest.approx(2.0)
    t, f = log["time"], log["fault_actuation"]
    assert np.all(f[t < 1.0, 0] == 0) and np.abs(f[t > 1.01, 0]).max() == pytest.approx(
        10.0, rel=1e-3
    )
    last = captured.out.splitlines()[-1]
    assert last.startswith("fault detected at 1.00") and "isolated: J1-f1" in last
    assert "[partial: the run ended 0.99" in last and "2 s isolation horizon]" in last
    from drake_fdi import SimulationResult

    loaded = SimulationResult.load(tmp_path / "log.npz")
    assert loaded.metadata["faults"][0]["kind"] == "resistance"
    assert loaded.metadata["faults"][0]["label"] == "J1-f1"
    assert loaded.pattern_labels == ["J1-f1", "J1-f2", "J2-f1", "J2-f2"]
    assert loaded.diagnosis.partial and loaded.diagnosis.isolated_faults == pytest.approx(
        {"J1-f1": 10.0}, rel=1e-3
    )
    np.testing.assert_array_equal(loaded["residual"], log["residual"])
    for name in ["residual.png", "isolation.png"]:
        assert (tmp_path / name).read_bytes()[:4] == b"\x89PNG"
    png = (tmp_path / "joints.png").read_bytes()
    assert png[:8] == b"\x89PNG\r\n\x1a\n" and len(png) > 10_000


@pytest.mark.sim
def test_console_script_help_documents_fault_syntax():
    out = subprocess.run(
        [sys.executable, "-m", "drake_fdi.cli", "simulate", "--help"],
        capture_output=True,
        text=True,
        check=True,
    ).stdout
    assert "KIND:joint=J[:SIZE=K]" in out and "examples:" in out
    assert "f1 increased resistance, f2 loss of efficiency" in out


@pytest.mark.sim
def test_simulate_with_the_observer_plots_both_residuals(tmp_path, capsys):
    status = main(
        [
            "simulate",
            "--fault",
            "efficiency:joint=1:magnitude=0.3:start=1",
            "--duration",
            "1.6",
            "--observer",
            "--quiet",
            "--out",
            str(tmp_path),
        ]
    )
    out = capsys.readouterr().out.splitlines()
    assert status == 0
    assert (tmp_path / "observer.png").is_file()
    assert out[-3].startswith("fault detected at 1.0")
    assert out[-2].startswith("momentum observer: fault detected at 1.00")
    assert "J2-f2" in out[-2]
    assert out[-1].startswith("combined: fault detected at 1.00") and "J2-f2" in out[-1]
    assert "[detected by the observer; isolated by the observer]" in out[-1]
    log = np.load(tmp_path / "log.npz")
    assert log["observer_residual"].shape == (len(log["time"]), 2)
    status = main(["simulate", "--observer", "--no-monitor", "--out", str(tmp_path / "x")])
    err = capsys.readouterr().err
    assert status == 2
    assert err == "drake-fdi: error: --observer runs beside the monitor: drop --no-monitor\n"


def test_a_run_the_machine_cannot_hold_is_refused_before_it_starts(capsys, tmp_path):
    """--duration 1e6 would log ~1e9 samples: refused with the estimate, nothing written."""
    assert main(["simulate", "--duration", "1e6", "--out", str(tmp_path / "o")]) == 2
    err = capsys.readouterr().err
    assert err.startswith("drake-fdi: error: duration 1e+06 s: a run would need ~961 GiB")
    assert err.rstrip().endswith("lower duration to at most 3.98e+03 s")
    assert not (tmp_path / "o").exists()


def test_a_reader_that_leaves_ends_the_command_without_a_traceback(monkeypatch):
    """``drake-fdi ... | head``: the pipe closes under the command; exit 141 (SIGPIPE's
    code in a shell), nothing on stderr."""
    import io
    import os

    read, write = os.pipe()
    os.close(read)  # the reader has left
    stream = io.TextIOWrapper(os.fdopen(write, "wb", buffering=0), write_through=True)
    monkeypatch.setattr(sys, "stdout", stream)
    try:
        assert main(["campaign", "--print-config"]) == 141
    finally:
        monkeypatch.undo()
        stream.close()
