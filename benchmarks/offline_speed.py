"""Speed of the offline kernels: energy regressor, offline residual, identification.

    python benchmarks/offline_speed.py [--repeats 5] [--out benchmarks/results/offline_speed.json]

Measures, interleaved over ``repeats`` rounds (this machine's speed drifts):
  regressor_arm / regressor_panda   rows of Y(q, q̇) per second on 20 480 random states
  residual_arm / residual_panda     samples per second of EnergyBalance.residual on a log
                                    (the paper's 20 s nominal run; the shared Panda run)
  plant_calls_arm                   the same energies through one plant call per sample
  identify_arm / identify_panda     wall time of identify_energy_model on those logs
Targets (issue 9): offline residual >= 1e6 samples/s (arm), >= 1e5 (Panda);
identification of the Panda run <= 30 s.
"""

from __future__ import annotations

import argparse
import json
import statistics
import sys
import time
from pathlib import Path

import numpy as np
from _environment import environment

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT / "examples"))

import drake_fdi  # noqa: E402
from drake_fdi.arm import PAPER_FRICTION  # noqa: E402
from drake_fdi.model import scaled_inertia_context  # noqa: E402

DATA = ROOT.parent / "shared" / "data" / "franka_panda_gaz2019"


def _timed(function) -> float:
    start = time.perf_counter()
    function()
    return time.perf_counter() - start


def cases() -> dict:
    """name -> (callable, units of work for a throughput, or None for a wall time)."""
    import panda_real_data

    arm = drake_fdi.build_arm_diagram(monitor=False).plant
    run = drake_fdi.simulate_arm(monitor=False)
    t, x, u = run.time, np.hstack([run["q"], run["v"]]), run["commanded_actuation"]
    panda, tp, xp, up, fp = panda_real_data.panda_log(DATA)
    rng = np.random.default_rng(0)
    regressors = {
        name: drake_fdi.EnergyRegressor(p) for name, p in (("arm", arm), ("panda", panda))
    }
    states = {
        name: rng.normal(size=(20480, 2 * p.num_velocities()))
        for name, p in (("arm", arm), ("panda", panda))
    }
    balances = {
        "arm": drake_fdi.EnergyBalance(arm, PAPER_FRICTION),
        "panda": drake_fdi.EnergyBalance(panda, fp),
    }
    context = arm.CreateDefaultContext()

    def plant_calls():
        for row in x:
            arm.SetPositionsAndVelocities(context, row)
            arm.CalcKineticEnergy(context) + arm.CalcPotentialEnergy(context)

    prior = scaled_inertia_context(arm, 1.05)
    return {
        "regressor_arm": (lambda: regressors["arm"].rows(states["arm"]), 20480),
        "regressor_panda": (lambda: regressors["panda"].rows(states["panda"]), 20480),
        "residual_arm": (lambda: balances["arm"].residual(t, x, u, window=1.0), len(t)),
        "residual_panda": (lambda: balances["panda"].residual(tp, xp, up, window=1.0), len(tp)),
        "plant_calls_arm": (plant_calls, len(t)),
        "identify_arm": (
            lambda: drake_fdi.identify_energy_model(
                arm, t, x, u, friction=PAPER_FRICTION.scaled(1.2), prior=prior
            ),
            None,
        ),
        "identify_panda": (
            lambda: drake_fdi.identify_energy_model(panda, tp, xp, up, friction=fp),
            None,
        ),
    }


def run(*, repeats: int) -> dict:
    work = cases()
    times = {name: [] for name in work}
    for i in range(repeats):
        for name, (function, _) in work.items():
            times[name].append(_timed(function))
        print(
            f"round {i + 1}/{repeats}: " + ", ".join(f"{k} {v[-1]:.3g} s" for k, v in times.items())
        )
    median = {name: statistics.median(v) for name, v in times.items()}
    throughput = {name: n / median[name] for name, (_, n) in work.items() if n}
    return {
        **environment(),
        "repeats": repeats,
        "times_s": times,
        "median_s": median,
        "samples_per_s": throughput,
        "ratio_regressor_over_plant_calls_arm": throughput["residual_arm"]
        / throughput["plant_calls_arm"],
        "targets": {
            "residual_arm >= 1e6 samples/s": throughput["residual_arm"] >= 1e6,
            "residual_panda >= 1e5 samples/s": throughput["residual_panda"] >= 1e5,
            "identify_panda <= 30 s": median["identify_panda"] <= 30.0,
        },
    }


def main():
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--repeats", type=int, default=5)
    parser.add_argument(
        "--out", type=Path, default=Path(__file__).parent / "results" / "offline_speed.json"
    )
    args = parser.parse_args()
    summary = run(repeats=args.repeats)
    args.out.parent.mkdir(parents=True, exist_ok=True)
    args.out.write_text(json.dumps(summary, indent=2) + "\n")
    print(json.dumps({k: summary[k] for k in ("samples_per_s", "median_s", "targets")}, indent=1))
    print(f"wrote {args.out}")


if __name__ == "__main__":
    main()
