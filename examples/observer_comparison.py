"""Energy residual or momentum observer? Both on the same runs of the paper's arm.

    python examples/observer_comparison.py [--out out/observer_comparison]
        [--model out/profiles/good_encoders/commissioning]

1. Noise-free, exact model: the paper's four single faults (f1 = 10 % of the joint's
   largest control torque, f2 = 5 % loss of efficiency, onset 10 s), each method's
   detection delay, isolation and identification error (table.md, table.json).
2. One run under the good-encoder sensing profile (2^18 ticks/rev, 1e-5 rad, velocity
   from the measured positions, 0.5 N m torque noise, the model identified and the
   thresholds calibrated by examples/campaign_profiles.py in ``--model``), a 5 % loss of
   efficiency on J1 at 10 s: both residuals in one figure (both_residuals.png).
"""

import argparse
import json
from pathlib import Path

import numpy as np

import drake_fdi
from drake_fdi.diagnosis import Diagnosis
from drake_fdi.monitor import MonitorConfig
from drake_fdi.paper import PAPER_FAULT_START, PAPER_LABELS, fault_spec
from drake_fdi.plotting import plot_observer

HORIZON = 2.0


def single_fault_table(duration: float = 12.5) -> list[dict]:
    """Both methods on each of the paper's single faults (noise-free, exact model)."""
    nominal = drake_fdi.simulate_arm(monitor=False)
    max_torque = np.abs(nominal["commanded_actuation"]).max(axis=0)
    config = MonitorConfig(observe=True)
    rows = []
    for label in PAPER_LABELS:
        spec = fault_spec(label, max_torque)
        fault = drake_fdi.make_fault(**spec)
        result = drake_fdi.simulate_arm([fault], duration=duration, monitor_config=config)
        row = {"fault": label, "magnitude": fault.size}
        for method, key in (("energy", "diagnosis"), ("observer", "observer_diagnosis")):
            d = Diagnosis.from_dict(result.metadata[key])
            found = d.isolated_faults
            row[method] = {
                "delay_ms": 1e3 * (d.detection_time - PAPER_FAULT_START),
                "isolated": "+".join(sorted(found)) or d.status.label,
                "identification_error": abs(found[label] - fault.size) / fault.size
                if label in found
                else None,
            }
        rows.append(row)
    return rows


def table_markdown(rows) -> str:
    lines = [
        "| fault | K | energy: delay | isolated | K error | observer: delay | isolated | K error |",
        "|---|---|---|---|---|---|---|---|",
    ]
    for r in rows:
        cells = [r["fault"], f"{r['magnitude']:.4g}"]
        for method in ("energy", "observer"):
            m = r[method]
            err = m["identification_error"]
            cells += [
                f"{m['delay_ms']:.1f} ms",
                m["isolated"],
                "—" if err is None else f"{err:.1e}",
            ]
        lines.append("| " + " | ".join(cells) + " |")
    return "\n".join(lines) + "\n"


def sensed_run(model_folder: Path):
    """A 5 % loss of efficiency on J1 at 10 s under the good-encoder profile."""
    from drake_fdi.scenario import loads_scenario, simulate_scenario

    calibration = json.loads((model_folder / "commissioning.json").read_text())
    thresholds = ", ".join(f"{th:.6g}" for th in calibration["observer_thresholds"])
    scenario = loads_scenario(f"""\
duration: 14.0
faults: [!LossOfEfficiency {{actuator: 0, fraction: 0.05, start: 10.0}}]
sensing: {{rate: 1000.0, ticks_per_revolution: 262144, position_noise: 1.0e-05,
          torque_noise: 0.5, controller_cutoff: 100.0, monitor_cutoff: 10.0}}
model: {{identified: {model_folder / "model.json"}}}
monitor: {{floor: {calibration["floor"]:.6g}, isolator: {{horizon: {HORIZON}}}, observe: true,
          observer: {{joint_thresholds: [{thresholds}]}}}}
seed: 7
""")
    return simulate_scenario(scenario)


def main():
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--out", type=Path, default=Path("out/observer_comparison"))
    parser.add_argument(
        "--model", type=Path, default=Path("out/profiles/good_encoders/commissioning")
    )
    args = parser.parse_args()
    args.out.mkdir(parents=True, exist_ok=True)
    rows = single_fault_table()
    (args.out / "table.json").write_text(json.dumps(rows, indent=1) + "\n")
    (args.out / "table.md").write_text(table_markdown(rows))
    print(table_markdown(rows))
    if (args.model / "commissioning.json").is_file():
        result = sensed_run(args.model)
        title = "J1: 5 % loss of efficiency at 10 s, good encoders, identified model"
        plot_observer(result, args.out / "both_residuals.png", title=title)
        for key in ("diagnosis", "observer_diagnosis"):
            print(key, Diagnosis.from_dict(result.metadata[key]).summary())
    else:
        print(f"no {args.model / 'commissioning.json'}: run examples/campaign_profiles.py first")


if __name__ == "__main__":
    main()
