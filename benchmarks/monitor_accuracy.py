"""What sampling costs in accuracy: the paper's runs with the sampled monitor (the default)
and with the continuous chain, noise-free, exact model.

    python benchmarks/monitor_accuracy.py [--out benchmarks/results/monitor_accuracy.json]

For each implementation: the nominal run's largest |r_E| (the floor noise-free data
needs), and for the paper's 4 single faults and 4 pairs (Table I, onset 10 s, isolation
horizon 9.5 s) the detection delay, the correlations σ, the isolated patterns and the
identification errors; then the largest difference between the two implementations of
each. Both run the same Scenario, the monitor's implementation aside. Writes JSON.
"""

from __future__ import annotations

import argparse
import dataclasses
import json
from pathlib import Path

import numpy as np
from _environment import environment

from drake_fdi.faults import make_fault
from drake_fdi.paper import PAIRS, PAPER_FAULT_START, SINGLE, fault_spec, scenario
from drake_fdi.paper import summarize as paper_summary
from drake_fdi.scenario import simulate_scenario

ROOT = Path(__file__).resolve().parent.parent
IMPLEMENTATIONS = ("sampled", "continuous")


def with_implementation(base, implementation: str):
    monitor = dataclasses.replace(base.monitor, implementation=implementation)
    return dataclasses.replace(base, monitor=monitor)


def run(implementation: str) -> dict:
    nominal = simulate_scenario(with_implementation(scenario(), implementation))
    max_torque = np.abs(nominal["commanded_actuation"]).max(axis=0)
    out = {
        "nominal_max_abs_residual_J": float(np.abs(nominal["residual"]).max()),
        "nominal_detected": nominal.diagnosis.detected,
        "cases": {},
    }
    for case in (*SINGLE, *PAIRS):
        specs = [fault_spec(label, max_torque) for label in case]
        base = scenario(make_fault(**spec) for spec in specs)
        result = simulate_scenario(with_implementation(base, implementation))
        truth = [s.get("magnitude", s.get("fraction")) for s in specs]
        entry = paper_summary(result, case, truth)
        t_d = entry["detection_time"]
        entry["delay_s"] = None if t_d is None else t_d - PAPER_FAULT_START
        out["cases"][" + ".join(case)] = entry
    return out


def compare(results: dict) -> dict:
    a, b = (results[name]["cases"] for name in IMPLEMENTATIONS)
    delays = [abs(a[c]["delay_s"] - b[c]["delay_s"]) for c in a]
    sigma = [
        abs(a[c]["correlation"][lab] - b[c]["correlation"][lab])
        for c in a
        for lab in a[c]["correlation"]
    ]
    errors = {
        name: [e for c in r["cases"].values() for e in c["identification_error"].values()]
        for name, r in results.items()
    }
    return {
        "max_delay_difference_s": max(delays),
        "max_correlation_difference": max(sigma),
        "same_isolation": all(a[c]["isolated"] == b[c]["isolated"] for c in a),
        "isolated_right": {
            name: sum(
                sorted(c["isolated"]) == sorted(f["label"] for f in c["faults"])
                for c in r["cases"].values()
            )
            for name, r in results.items()
        },
        "max_identification_error": {name: max(e) for name, e in errors.items()},
    }


def main():
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument(
        "--out", type=Path, default=ROOT / "benchmarks" / "results" / "monitor_accuracy.json"
    )
    args = parser.parse_args()
    results = {name: run(name) for name in IMPLEMENTATIONS}
    report = {
        **environment(),
        "scenario": "the paper's runs: arm, PID, 20 s, faults at 10 s, horizon 9.5 s, "
        "noise-free, exact model",
        "implementations": results,
        "comparison": compare(results),
    }
    args.out.parent.mkdir(parents=True, exist_ok=True)
    args.out.write_text(json.dumps(report, indent=1) + "\n", encoding="utf-8")
    print(json.dumps(report["comparison"], indent=1))
    for name, r in results.items():
        delays = [c["delay_s"] for c in r["cases"].values()]
        print(
            f"{name}: nominal max |r_E| {r['nominal_max_abs_residual_J']:.3g} J; delays "
            f"{min(delays) * 1e3:.1f}-{max(delays) * 1e3:.1f} ms"
        )


if __name__ == "__main__":
    main()
