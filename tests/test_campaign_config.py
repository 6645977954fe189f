"""A campaign config either runs or is refused before anything runs: every field a run
checks, the YAML itself, and what a run would cost (no simulation)."""

import math
from pathlib import Path

import pytest
from campaign_fakes import SHORT, inline

from drake_fdi.campaign import EXAMPLE_CONFIG, CampaignConfig, load_campaign, loads_campaign
from drake_fdi.campaign import run_campaign as run
from drake_fdi.campaign.cost import RunCost, check_total
from drake_fdi.cli import main

BASE = SHORT.format(runs=2)


def refused(text: str) -> str:
    with pytest.raises(ValueError) as e:
        loads_campaign(text)
    return str(e.value)


def test_every_field_a_run_checks_is_checked_when_read():
    assert refused(BASE.replace("[0.3, 0.3]", "[0.5, 2.0]")) == (
        "campaign: faults['efficiency']: fraction must be in (0, 1], got 2.0"
    )
    assert refused(BASE + "actuators: [5]\n") == (
        "campaign: actuators must be indices of the robot's actuators (0 to 1: it has 2), got [5]"
    )
    assert refused(BASE + "actuators: [1, 1]\n") == (
        "campaign: actuators must be a list of distinct actuator indices (integers >= 0; "
        "empty: every actuator), got [1, 1]"
    )
    assert refused(BASE.replace("seed: 4", "seed: -1")) == (
        "campaign: seed must be an integer in [0, 2**63), got -1"
    )
    assert refused(
        BASE.replace("duration: 1.5", "duration: 1.5\n  model: {identified: no.json}")
    ) == (
        f"campaign: base.model.identified: cannot read {str(Path.cwd() / 'no.json')!r}: No "
        "such file or directory (a relative path is read from the YAML file's folder)"
    )
    vibration = BASE.replace("efficiency: [0.3, 0.3]", "vibration: [1.0, 1.0]")
    assert refused(vibration + "vibration_frequency: 5000\n") == (
        "campaign: vibration_frequency 5000 Hz needs integrator steps <= 1/(8 f) = 0.025 "
        "ms, but base.simulator.max_step_size is 0.977 ms: lower the frequency or the "
        "max_step_size"
    )
    fault = "  faults: [!LossOfEfficiency {actuator: 1, fraction: 0.1, start: 0.5}]\n"
    assert refused(BASE + fault) == (
        "campaign: base.faults must be empty: the campaign draws each run's fault (from "
        "faults, actuators, onset), got 1 fault(s)"
    )
    assert refused(BASE + "  seed: 3\n") == (
        "campaign: base.seed must be 0: each run's seed is drawn from the campaign's seed "
        "and its index; set seed instead, got base.seed: 3"
    )
    assert refused(BASE + "  model: {mass_error: 0.05}\n") == (
        "campaign: base.model.mass_error must be 0: the campaign draws it per run from "
        "mass_error; give mass_error: [0.05, 0.05] instead, got 0.05"
    )
    assert refused(BASE + "mass_error: [-0.5, 1.0]\n") == (
        "campaign: mass_error must be [min, max] with -1 < min <= max < 1, got [-0.5, 1.0]"
    )
    assert refused("onset: [5.0, 30.0]\n") == (
        "campaign: onset must end before the base scenario's duration (20 s), got [5.0, 30.0]"
    )
    assert refused("faults: {jam: [1.0, 2.0]}\n").startswith("campaign: faults must map some of")
    assert isinstance(loads_campaign(EXAMPLE_CONFIG), CampaignConfig)
    assert math.isclose(loads_campaign(EXAMPLE_CONFIG).base.sensing.position_noise, 1e-5)


def test_yaml_errors_name_the_file_line_or_field(tmp_path):
    assert refused(BASE.replace("runs: 2", "runs: abc")) == (
        "campaign: runs must be an integer, got 'abc'"
    )
    assert refused(BASE.replace("duration: 1.5", "duration: 1.5\n  sensing: {rate: fast}")) == (
        "campaign: base.sensing.rate must be a number, got 'fast'"
    )
    assert refused("runs: 2\n\tbase: {}\n") == (
        "campaign: not valid YAML at line 2, column 1: found character '\\t' that cannot "
        "start any token"
    )
    assert refused("faults: [1, 2]\n") == "campaign: faults must be a mapping, got a list"
    assert refused("runs: 2\nruns: 3\n") == "campaign: line 2: 'runs' is given twice"
    assert refused("") == (
        "campaign: it is empty; expected a mapping of fields (drake-fdi campaign "
        "--print-config writes an example)"
    )
    assert refused(BASE + "  faults: [!Jammed {actuator: 1}]\n") == (
        "campaign: base.faults[0]: unknown tag !Jammed; expected one of "
        "['IncreasedResistance', 'LockedJoint', 'LossOfEfficiency', 'Vibration']"
    )
    assert refused(BASE + "  faults: 3\n") == (
        "campaign: base.faults must be a list of tagged faults (- !LossOfEfficiency "
        "{actuator: 1, fraction: 0.1, start: 5.0}), got 3"
    )
    assert refused(BASE + "  robot: {q0: [1.0, 2.0]}\n") == (
        "campaign: base.robot.q0 must map joint names to positions ({elbow_joint: 1.4}; "
        "joints not named: 0), got [1.0, 2.0]"
    )
    assert refused("nonsense: 1\n").startswith(
        "campaign: unknown field(s) ['nonsense']; expected some of ['actuators', 'base',"
    )
    assert refused("runs: 2\x00\n") == (
        "campaign: not YAML text (it holds NUL bytes); is it a YAML file?"
    )
    binary = tmp_path / "binary.yaml"
    binary.write_bytes(b"\x89PNG\r\n\x1a\n\x00\x00")
    with pytest.raises(ValueError) as e:
        load_campaign(binary)
    assert str(e.value) == (
        f"campaign {str(binary)!r}: not UTF-8 text (byte 0x89 at position 0); is it a YAML file?"
    )
    with pytest.raises(ValueError, match=r"cannot read the campaign '.*nothing.yaml': No such"):
        load_campaign(tmp_path / "nothing.yaml")
    control = tmp_path / "control.yaml"
    control.write_text("runs: 2\x0b\n")
    with pytest.raises(ValueError) as e:
        load_campaign(control)
    assert str(e.value) == (
        f"campaign {str(control)!r}: not YAML text (special characters are not allowed at "
        "position 7); is it a YAML file?"
    )


def test_the_cli_reports_config_errors_in_one_line(tmp_path, capsys):
    config = tmp_path / "campaign.yaml"
    config.write_text(BASE.replace("[0.3, 0.3]", "[0.5, 2.0]"))
    assert main(["campaign", str(config), "--out", str(tmp_path / "out")]) == 2
    assert capsys.readouterr().err == (
        f"drake-fdi: error: campaign {str(config)!r}: faults['efficiency']: fraction must "
        "be in (0, 1], got 2.0\n"
    )
    for flag, value, message in (
        ("--connect-timeout", "0", "--connect-timeout must be in (0, 3600], got '0'"),
        ("--connect-timeout", "1e9", "--connect-timeout must be in (0, 3600], got '1e9'"),
        ("--no-workers-timeout", "x", "--no-workers-timeout must be a number, got 'x'"),
        ("--max-hours", "-1", "--max-hours must be in (0, inf), got '-1'"),
    ):
        assert main(["campaign", str(config), "--out", str(tmp_path), flag, value]) == 2
        assert capsys.readouterr().err == f"drake-fdi: error: {message}\n"


def test_a_campaign_beyond_the_machine_is_refused_with_its_estimate(tmp_path, monkeypatch):
    assert refused(BASE.replace("duration: 1.5", "duration: 1.0e6")) == (
        "campaign: base.duration 1e+06 s: a run would need ~60.3 GiB of memory (64000001 "
        "log samples x 42 values x 8 B x 3) and ~11.6 days of wall time (1 s per simulated "
        "second, an estimate); the limits are 4 GiB and 1 day per run: lower base.duration "
        "to at most 6.37e+04 s"
    )
    cost = RunCost(duration=3600.0, log_period=1 / 64, logged_values=42)
    assert cost.memory < 4 * 2**30 and cost.wall == 3600.0
    check_total(cost, 24, 1, 24.0)  # a day exactly: allowed
    with pytest.raises(ValueError) as e:
        check_total(cost, 200, 2, 24.0)
    assert str(e.value) == (
        "200 runs of 3600 s would take ~4.17 days on 2 workers (1 s of wall per simulated "
        "second, an estimate), beyond --max-hours 24: lower runs or base.duration, add "
        "workers, or raise --max-hours"
    )
    # run_campaign refuses it before running anything
    made = inline(monkeypatch)
    text = BASE.replace("runs: 2", "runs: 100").replace("duration: 1.5", "duration: 1800.0")
    with pytest.raises(ValueError, match=r"^100 runs of 1800 s would take ~2.08 days on 1 worker"):
        run(loads_campaign(text), tmp_path / "out", workers=1, progress=False, config_text=text)
    assert made[0].submitted == [] and made[0].closed
    assert not list((tmp_path / "out" / "runs").iterdir())


def test_a_run_beyond_the_wall_time_limit_alone_is_refused_without_logs():
    cost = RunCost(duration=1.0e5, log_period=1 / 64, logged_values=0)
    assert cost.memory < 4 * 2**30  # the memory is the worker's only
    with pytest.raises(ValueError) as e:
        cost.check()
    assert str(e.value) == (
        "base.duration 100000 s: a run would need ~180 MiB of memory (6400001 log samples x "
        "0 values x 8 B x 3) and ~1.16 days of wall time (1 s per simulated second, an "
        "estimate); the limits are 4 GiB and 1 day per run: lower base.duration to at most "
        "8.64e+04 s"
    )


def test_run_campaign_checks_its_options_first(tmp_path):
    config = loads_campaign(SHORT.format(runs=1))
    for scheduler in (5, "", True):
        with pytest.raises(ValueError, match=r"scheduler must be a Dask scheduler's address"):
            run(config, tmp_path, scheduler=scheduler)
    with pytest.raises(ValueError, match=r"workers must be an integer >= 1, got 0"):
        run(config, tmp_path, workers=0)
    with pytest.raises(ValueError, match=r"connect_timeout must be a number > 0, got 0"):
        run(config, tmp_path, connect_timeout=0)
    with pytest.raises(ValueError, match=r"config_text must be the YAML of config"):
        run(config, tmp_path, config_text=SHORT.format(runs=1).replace("seed: 4", "seed: 6"))
    assert not list(tmp_path.iterdir())  # refused before anything is written


def test_print_config_shows_the_files_values_with_every_field(tmp_path, capsys):
    config = tmp_path / "campaign.yaml"
    config.write_text(BASE + "commissioning: {margin: 2.0}\n")
    assert main(["campaign", str(config), "--print-config"]) == 0
    text = capsys.readouterr().out
    assert text.startswith(f"# {config} with every field, the defaults filled in")
    for line in (
        "runs: 2\n",  # the file's, not the example's 200
        "seed: 4\n",
        "  duration: 1.5\n",
        "  robot:\n    model: arm\n    base: ''\n    joints: []\n",
        "  trajectory: !PaperTrajectory\n    q0_offset: [0.0, 0.0]\n",
        "  controller: !PidGains\n    kp: [10000.0, 4000.0]\n",
        "  friction:\n    coulomb: [1.0]\n    viscous: [1.0]\n",
        "  simulator:\n    integration_scheme: runge_kutta3\n",
        "commissioning:\n  identify: true\n",
        "  margin: 2.0\n",  # the file's
        "  calibration_runs: 3\n",  # a default
    ):
        assert line in text, line
    again = tmp_path / "again.yaml"
    again.write_text(text)
    assert load_campaign(again).runs == 2  # it loads back
    assert main(["campaign", "--print-config"]) == 0  # no FILE: the example, as before
    assert capsys.readouterr().out == EXAMPLE_CONFIG
    assert main(["campaign", str(tmp_path / "none.yaml"), "--print-config"]) == 2
    assert capsys.readouterr().err == (
        f"drake-fdi: error: CONFIG {str(tmp_path / 'none.yaml')!r} is not a file\n"
    )
