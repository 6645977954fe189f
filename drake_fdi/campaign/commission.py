"""A campaign's commissioning: its monitor's model and thresholds from nominal runs.

What a user does on a robot before monitoring it, done once before the campaign's runs
(see :class:`~drake_fdi.campaign.config.CommissioningConfig`): record a nominal run and
identify the monitor's model from it (from a prior), record a second one and calibrate
the energy floor and the observer's thresholds on it. The result is saved in
``DIR/commissioning/`` and folded into the config the runs get, so a worker on another
machine receives the model with its run; a campaign that resumes reads it back instead of
commissioning again (the folder's lock and identity guarantee it is this campaign's).

Files:

- ``model.json``: the identified model (:meth:`~drake_fdi.model.EnergyModel.save`);
- ``calibration.json``: the energy threshold (:class:`~drake_fdi.calibration.
  ThresholdCalibration`);
- ``commissioning.json``: what the runs use (the energy floor and speed gains, the
  observer's thresholds and gains, the isolator's noise floor, the model error the
  floor covers) and the reports
  (identification fit and held-out figures, the residuals' maxima, wall time), written
  last: its presence says the commissioning is complete;
- ``identification.png`` (the identification run's residual under the prior and the
  identified model) and ``calibration.png`` (the calibration run's residual and band).
"""

from __future__ import annotations

import dataclasses
import json
import time

from drake_fdi.campaign.config import CampaignConfig, NominalRun

__all__ = ["COMMISSIONING", "commission", "commissioning_digests"]

#: The folder (in the campaign's) holding the commissioning's files.
COMMISSIONING = "commissioning"

#: The file saying the commissioning is complete (written last).
RECORD = "commissioning.json"

#: The files whose digests a run's record carries (those that exist).
DIGESTED = (RECORD, "model.json", "calibration.json")

#: A plausible energy floor (J): above, no fault of a robot arm would show.
MAX_FLOOR = 1e6


def commissioning_digests(where) -> dict[str, str]:
    """{file name: the first 16 hex digits of its SHA-256} of the commissioning files in
    ``where`` (:data:`DIGESTED`, those that exist): what a run's record carries, so that
    a resumed campaign tells a commissioning edited since its runs were made.

    Args:
        where: the ``commissioning/`` folder.
    """
    import hashlib
    from pathlib import Path

    out = {}
    for name in DIGESTED:
        path = Path(where) / name
        if path.is_file():
            out[name] = hashlib.sha256(path.read_bytes()).hexdigest()[:16]
    return out


def commission(config: CampaignConfig, folder, *, say=print) -> CampaignConfig:
    """The config the runs get: ``config`` with its monitor commissioned (the model and
    thresholds of ``DIR/commissioning/``, computed now or read back), and no
    ``commissioning`` left. ``config`` itself when it has none.

    Args:
        config: the campaign (checked).
        folder: its :class:`~drake_fdi.campaign.folder.CampaignFolder` (locked).
        say: prints one line of progress.
    """
    if config.commissioning is None:
        return config
    where = folder.path / COMMISSIONING
    record_path = where / RECORD
    if where.exists() and not where.is_dir():
        raise ValueError(
            f"--out {str(folder.path)!r}: {str(where)!r} is a file, not the commissioning "
            "folder: move it away to commission again"
        )
    if record_path.is_file():
        record, model_text = _read_back(config, where)
        say(f"campaign: commissioning read back from {where}")
    else:
        record, model_text = _commission(config, where, say=say)
    return _commissioned(config, record, model_text, where)


def _read_back(config: CampaignConfig, where) -> tuple[dict, str]:
    """(record, model text) of a complete ``commissioning/`` folder, every field the runs
    use checked: ValueError naming the file and the field (one line), or the
    commissioning that the config does not ask for (``identified`` against
    ``commissioning.identify``)."""
    import math

    path = where / RECORD
    again = f"remove {str(where)!r} to commission again"
    try:
        record = json.loads(path.read_text(encoding="utf-8"))
    except (OSError, UnicodeDecodeError, ValueError) as e:
        reason = getattr(e, "strerror", None) or " ".join(str(e).split())
        raise ValueError(f"{str(path)!r}: cannot be read back ({reason}); {again}") from None
    if not isinstance(record, dict):
        raise ValueError(f"{str(path)!r}: expected a JSON object, got {type(record).__name__}")

    def number(name, value, *, low, positive=False, high=math.inf):
        if (
            isinstance(value, bool)
            or not isinstance(value, int | float)
            or not math.isfinite(value)
            or (value <= low if positive else value < low)
            or value > high
        ):
            bound = f"> {low:g}" if positive else f">= {low:g}"
            limit = f" and <= {high:g}" if math.isfinite(high) else ""
            raise ValueError(
                f"{str(path)!r}: {name} must be a finite number {bound}{limit}, got {value!r}; "
                f"{again}"
            )
        return float(value)

    for name in ("identified", "floor"):
        if name not in record:
            raise ValueError(f"{str(path)!r}: {name} is missing; {again}")
    if not isinstance(record["identified"], bool):
        raise ValueError(
            f"{str(path)!r}: identified must be true or false, got {record['identified']!r}"
        )
    if record["identified"] != config.commissioning.identify:
        raise ValueError(
            f"{str(path)!r}: identified is {str(record['identified']).lower()}, but the "
            f"campaign's commissioning.identify is {str(config.commissioning.identify).lower()}"
            f" (was the file edited?); {again}"
        )
    number("floor", record["floor"], low=0.0, positive=True, high=MAX_FLOOR)
    for name in ("model_error_covered", "isolator_noise_floor"):
        if name in record:
            number(name, record[name], low=0.0)
    for name, positive in (
        ("speed_gains", False),
        ("observer_thresholds", True),
        ("observer_speed_gains", False),
        ("observer_torque_gains", False),
    ):
        values = record.get(name, [])
        if not isinstance(values, list):
            raise ValueError(f"{str(path)!r}: {name} must be a list of numbers, got {values!r}")
        for i, value in enumerate(values):
            number(f"{name}[{i}]", value, low=0.0, positive=positive)
    model_text = ""
    if record["identified"]:
        model = where / "model.json"
        try:
            model_text = model.read_text(encoding="utf-8")
            data = json.loads(model_text)
        except (OSError, UnicodeDecodeError, ValueError) as e:
            reason = getattr(e, "strerror", None) or " ".join(str(e).split())
            raise ValueError(
                f"{str(model)!r}: cannot be read back ({reason}; truncated?); {again}"
            ) from None
        if not isinstance(data, dict) or "bodies" not in data:
            raise ValueError(f"{str(model)!r}: not a model file (no 'bodies'); {again}")
    return record, model_text


def _commissioned(config, record: dict, model_text: str, where) -> CampaignConfig:
    base = dataclasses.replace(config.base)
    if model_text:
        base.model = dataclasses.replace(
            base.model, identified=str(where / "model.json"), identified_data=model_text
        )
    monitor = dataclasses.replace(
        base.monitor,
        floor=float(record["floor"]),
        speed_gains=[float(k) for k in record.get("speed_gains", [])],
        model_error_covered=float(record.get("model_error_covered", 0.0)),
    )
    if record.get("observer_thresholds"):
        monitor.observer = dataclasses.replace(
            monitor.observer,
            joint_thresholds=[float(v) for v in record["observer_thresholds"]],
            speed_gains=[float(v) for v in record.get("observer_speed_gains", [])],
            torque_gains=[float(v) for v in record.get("observer_torque_gains", [])],
        )
    if record.get("isolator_noise_floor"):
        monitor.isolator = dataclasses.replace(
            monitor.isolator, noise_floor=float(record["isolator_noise_floor"])
        )
    base.monitor = monitor
    return dataclasses.replace(config, base=base, commissioning=None)


def nominal_scenario(config: CampaignConfig, run: NominalRun):
    """The Scenario of a commissioning run: the base, fault-free, without the monitor,
    logged at the sensors' rate."""
    base = config.base
    return dataclasses.replace(
        base,
        faults=[],
        monitored=False,
        seed=run.seed,
        duration=run.duration or base.duration,
        trajectory=run.trajectory if run.trajectory is not None else base.trajectory,
        log_period=0.0,
        log_monitor=False,
    )


def _record_run(config, run: NominalRun, what: str, say):
    """Simulates a commissioning run; returns (plant, t, x, u, which signals)."""
    from drake_fdi.scenario import scenario_diagram

    scenario = nominal_scenario(config, run)
    start = time.perf_counter()
    try:
        handles = scenario_diagram(scenario)
        result = handles.simulate(scenario.duration, simulator_config=scenario.simulator_config())
    except (ValueError, RuntimeError) as e:
        message = " ".join(str(e).split())
        raise ValueError(f"commissioning.{what}: the nominal run failed: {message}") from None
    t, x, u = result.monitor_log()
    signals = "measured" if "q_measured" in result else "true"
    say(
        f"campaign: commissioning: {what} run recorded ({scenario.duration:g} s, seed "
        f"{run.seed}, {signals} signals; {time.perf_counter() - start:.1f} s)"
    )
    return handles.plant, scenario, t, x, u, signals


def _commission(config: CampaignConfig, where, *, say) -> tuple[dict, str]:
    """Commissions the monitor; writes ``where``; returns (record, model text)."""
    import numpy as np

    from drake_fdi._outputs import write_atomically
    from drake_fdi.energy import EnergyBalance
    from drake_fdi.identification import identify_energy_model
    from drake_fdi.model import EnergyModel
    from drake_fdi.plotting import plot_identification

    spec = config.commissioning
    monitor = config.base.monitor
    start = time.perf_counter()
    where.mkdir(parents=True, exist_ok=True)
    record: dict = {"identified": spec.identify}
    model_text = ""
    if spec.identify:
        plant, scenario, t, x, u, signals = _record_run(
            config, spec.identification, "identification", say
        )
        prior = EnergyModel.prior(
            plant,
            scenario.friction.model(plant.num_velocities()),
            mass_error=spec.prior_mass_error,
            friction_error=spec.prior_friction_error,
        )
        try:
            model = identify_energy_model(
                plant,
                t,
                x,
                u,
                prior=prior,
                window=monitor.window,
                balances=tuple(spec.balances),
            )
        except ValueError as e:
            raise ValueError(f"commissioning.identification: {e}") from None
        model.save(where / "model.json")
        model_text = (where / "model.json").read_text(encoding="utf-8")
        fit, heldout = model.report["fit"], model.report["heldout"]
        record["identification"] = {
            "signals": signals,
            "fit": fit,
            "heldout": heldout,
            "prior": model.report["prior"],
            "excitation": {k: model.report["excitation"][k] for k in ("rank", "condition_number")},
        }
        balance = {
            "prior": EnergyBalance(plant, prior).residual(t, x, u, window=monitor.window),
            "identified": EnergyBalance(plant, model).residual(t, x, u, window=monitor.window),
        }
        plot_identification(
            t,
            balance,
            block=float(model.report["block"]),
            path=where / "identification.png",
            title="Identification run: the residual, prior and identified model",
        )
        say(
            f"campaign: commissioning: model identified (held-out residual std "
            f"{heldout['std']:.3g} J, max {heldout['max']:.3g} J; prior: std "
            f"{model.report['prior']['std']:.3g} J)"
        )
    motion = spec.bands == "motion"
    runs = [
        dataclasses.replace(spec.calibration, seed=(spec.calibration.seed + k) % 2**32)
        for k in range(spec.calibration_runs)
    ]
    logs, calibrations, noise_floors, observers, covered = [], [], [], [], []
    for run in runs:
        plant, scenario, t, x, u, signals = _record_run(config, run, "calibration", say)
        model = _model(config, plant, scenario, model_text)
        calibration, noise_floor, observer = _calibrate(plant, t, x, u, model, spec, monitor)
        logs.append((t, x, u))
        calibrations.append(calibration)
        noise_floors.append(noise_floor)
        observers.append(observer)
        covered.append(calibration.model_error_covered)
    # Each band covers every calibration run: the largest floor, gain and threshold.
    calibration = dataclasses.replace(
        calibrations[0],
        floor=max(c.floor for c in calibrations),
        speed_gain=tuple(np.max([c.speed_gain for c in calibrations], axis=0).tolist()),
        covered=max(c.covered for c in calibrations),
        model_error_covered=max(covered),
    )
    noise_floor = max(noise_floors)
    observer = np.max(observers, axis=0) if monitor.observe else np.zeros((3, 0))
    if spec.margin is None:  # the stated rate, from all the runs together
        calibration, observer = _calibrate_for_rate(plant, logs, model, spec, monitor, observer)
    thresholds = observer[0].tolist()
    speed_gains, torque_gains = (observer[1].tolist(), observer[2].tolist()) if motion else ([], [])
    calibration.save(where / "calibration.json")
    balance = EnergyBalance(plant, model)
    residuals = {
        f"seed {run.seed}": balance.residual(t, x, u, window=monitor.window)
        for run, (t, x, u) in zip(runs, logs, strict=True)
    }
    t, x, _ = logs[0]
    band = calibration.on_log(t, x, plant.num_positions())  # floor (+ speed gains)
    plot_identification(
        t,
        residuals,
        block=float(scenario.duration),
        path=where / "calibration.png",
        band=band,
        title=f"Calibration runs: floor {calibration.floor:.3g} J = "
        + (
            f"{spec.margin:g} x max |r_E|"
            if spec.margin is not None
            else f"{100 * spec.false_alarm_rate:g} % false alarms per run"
        )
        + (" + speed gains" if any(calibration.speed_gain) else ""),
    )
    record.update(
        bands=spec.bands,
        floor=calibration.floor,
        speed_gains=list(calibration.speed_gain) if any(calibration.speed_gain) else [],
        observer_speed_gains=speed_gains,
        observer_torque_gains=torque_gains,
        calibration={
            "signals": signals,
            "seeds": [run.seed for run in runs],
            "max_residual": calibration.covered,
            "max_residual_by_run": [c.covered for c in calibrations],
            "floor_by_run": [c.floor for c in calibrations],
        },
        observer_thresholds=thresholds,
        isolator_noise_floor=noise_floor,
        model_error_covered=max(covered),
        margin=spec.margin,
        false_alarm_rate=calibration.false_alarm_rate,
        predicted_rate=calibration.predicted_rate,
        predicted_rate_interval=list(calibration.predicted_rate_interval),
        degrees_of_freedom=calibration.degrees_of_freedom,
        wall_time=time.perf_counter() - start,
    )
    joints = ", ".join(f"{th:.3g}" for th in thresholds)
    say(
        f"campaign: commissioning: floor {calibration.floor:.3g} J"
        + (f", observer thresholds [{joints}]" if monitor.observe else "")
        + f", isolator noise {noise_floor:.3g} J²"
        + (
            f", model error covered {record['model_error_covered']:.3g} J"
            if record["model_error_covered"]
            else ""
        )
        + f" ({record['wall_time']:.1f} s; saved in "
        f"{where})"
    )
    if calibration.false_alarm_rate:
        say(f"campaign: commissioning: energy {calibration.describe_rate()}")
    write_atomically(where / RECORD, json.dumps(record, indent=1, default=float) + "\n")
    return record, model_text


def _calibrate_for_rate(plant, logs, model, spec, monitor, observer):
    """The energy calibration and the observer's rows for ``spec.false_alarm_rate`` from
    every calibration run together (the tail of their maxima); the observer's motion
    bands keep the per-run envelope (margin 1.5)."""
    import numpy as np

    from drake_fdi.calibration import (
        calibrate_observer_thresholds_on_runs,
        calibrate_threshold_on_runs,
    )

    try:
        calibration = calibrate_threshold_on_runs(
            plant,
            logs,
            model=model,
            window=monitor.window,
            grow_with_speed=spec.bands == "motion",
            false_alarm_rate=spec.false_alarm_rate,
        )
        if monitor.observe and spec.bands != "motion":
            thresholds = calibrate_observer_thresholds_on_runs(
                plant,
                logs,
                model=model,
                gain=monitor.observer.gain,
                sample_period=monitor.observer.sample_period,
                false_alarm_rate=spec.false_alarm_rate,
            )
            observer = np.array([thresholds, np.zeros(len(thresholds)), np.zeros(len(thresholds))])
    except ValueError as e:
        raise ValueError(f"commissioning.calibration: {e}") from None
    return calibration, observer


def _calibrate(plant, t, x, u, model, spec, monitor):
    """One calibration run's (energy calibration, isolator noise floor, observer rows
    [thresholds, speed gains, torque gains])."""
    import numpy as np

    from drake_fdi.calibration import (
        calibrate_isolator_noise,
        calibrate_observer_bands,
        calibrate_observer_thresholds,
        calibrate_threshold,
    )

    motion = spec.bands == "motion"
    observer = {
        "model": model,
        "gain": monitor.observer.gain,
        "sample_period": monitor.observer.sample_period,
        "margin": spec.margin or 1.5,  # per run: the margin rule, or motion bands
    }
    try:
        calibration = calibrate_threshold(
            plant,
            t,
            x,
            u,
            model=model,
            window=monitor.window,
            margin=spec.margin or 1.5,
            grow_with_speed=motion,
        )
        noise_floor = calibrate_isolator_noise(
            plant,
            t,
            x,
            u,
            model=model,
            window=monitor.window,
            sample_period=monitor.isolator.sample_period,
            span=min(monitor.isolator.horizon, 0.5 * float(t[-1] - t[0])),
        )
        nv = plant.num_velocities()
        if not monitor.observe:
            rows = np.zeros((3, 0))
        elif motion:
            bands = calibrate_observer_bands(plant, t, x, u, **observer)
            rows = np.array([bands.thresholds, bands.speed_gains, bands.torque_gains])
        else:
            thresholds = calibrate_observer_thresholds(plant, t, x, u, **observer)
            rows = np.array([thresholds, np.zeros(nv), np.zeros(nv)])
    except ValueError as e:
        raise ValueError(f"commissioning.calibration: {e}") from None
    return calibration, noise_floor, rows


def _model(config, plant, scenario, model_text: str):
    """The monitor's model the thresholds are calibrated for."""
    from drake_fdi.model import EnergyModel

    if model_text:
        return EnergyModel.from_dict(json.loads(model_text), plant)
    data = config.base.model.identified_data
    if data:
        return EnergyModel.from_dict(json.loads(data), plant)
    # the exact model (the base's model errors are 0 with commissioning)
    return EnergyModel.prior(plant, scenario.friction.model(plant.num_velocities()))
