"""How small a loss of efficiency the monitor detects, with an exact and an uncertain model.

    python examples/sensitivity.py --out out/sensitivity

Sweeps the lost fraction K of eq. (12) on each joint of the paper's arm (fault at 10 s) and
records the detection delay and the identified fraction, once with the exact model
(threshold = 0.02 J floor) and once with the monitor's masses 5 % and friction 20 % off and a
threshold that provably covers that error (18)–(19). Writes a figure and a JSON table.
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path

from drake_fdi import LossOfEfficiency
from drake_fdi.paper import scenario
from drake_fdi.runs import simulate_scenarios
from drake_fdi.scenario import ModelConfig

FRACTIONS = (0.002, 0.005, 0.01, 0.02, 0.05, 0.1, 0.2, 0.5)
MODELS = {
    "exact model": ModelConfig(),
    "masses 5 %, friction 20 % off": ModelConfig(mass_error=0.05, friction_error=0.2),
}


def study(*, fractions=FRACTIONS, joints=(0, 1), processes: int = 2, progress=None) -> list:
    """One row per (model, joint, fraction): detection delay, status, identified K."""
    cases, scenarios = [], []
    for name, model in MODELS.items():
        for j in joints:
            for k in fractions:
                run = scenario([LossOfEfficiency(j, k, start=10.0)])  # the paper's timeline
                run.model = model
                scenarios.append(run)
                cases.append({"model": name, "joint": j, "fraction": k})
    results = simulate_scenarios(scenarios, workers=processes, progress=progress)
    rows = []
    for case, r in zip(cases, results, strict=True):
        d = r.diagnosis
        label = r.metadata["faults"][0]["label"]  # e.g. "J2-f2"
        rows.append(
            dict(
                model=case["model"],
                joint=case["joint"] + 1,
                fraction=case["fraction"],
                detection_delay=d.detection_time - 10.0 if d.detected else None,
                status=d.status.label,
                identified=d.isolated_faults.get(label, 0.0),
            )
        )
    return rows


def main():
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--out", type=Path, default=Path("out/sensitivity"))
    parser.add_argument("--processes", type=int, default=2)
    args = parser.parse_args()
    rows = study(
        processes=args.processes, progress=lambda d, n, c: print(f"{d}/{n} runs", flush=True)
    )
    args.out.mkdir(parents=True, exist_ok=True)
    (args.out / "sensitivity.json").write_text(json.dumps(rows, indent=2) + "\n")
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(figsize=(7, 4))
    for (model, joint), style in zip(
        [(m, j) for m in MODELS for j in (1, 2)], ["-o", "-s", "--o", "--s"], strict=True
    ):
        sel = [r for r in rows if r["model"] == model and r["joint"] == joint]
        k = [r["fraction"] for r in sel if r["detection_delay"] is not None]
        d = [1e3 * r["detection_delay"] for r in sel if r["detection_delay"] is not None]
        ax.plot(k, d, style, label=f"J{joint}, {model}")
    ax.set_xscale("log")
    ax.set_yscale("log")
    ax.set_xlabel("lost fraction K (eq. 12)")
    ax.set_ylabel("detection delay (ms); missing = not detected")
    ax.grid(alpha=0.3, which="both")
    ax.legend(fontsize=8)
    fig.tight_layout()
    fig.savefig(args.out / "sensitivity.png", dpi=110)
    for r in rows:
        delay = (
            "not detected"
            if r["detection_delay"] is None
            else f"{1e3 * r['detection_delay']:.1f} ms"
        )
        print(
            f"{r['model']:>30}  J{r['joint']}  K={r['fraction']:<6} {delay:>14}  "
            f"identified {r['identified']:.4f}"
        )
    print(f"wrote {args.out / 'sensitivity.png'}, {args.out / 'sensitivity.json'}")


if __name__ == "__main__":
    main()
