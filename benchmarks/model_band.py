"""Cost of the model band (drake_fdi.uncertainty) in the sampled monitor's kernel.

    python benchmarks/model_band.py [--repeats 5] [--out benchmarks/results/model_band.json]

An identified model on the paper's arm (its 20 s nominal run, prior +5 % inertias, +20 %
friction) and on the shared Panda run, the kernel with the band (z = 3) and without
(z = 0), interleaved over ``repeats`` rounds:
  log_*     MonitorKernel.run on the whole log (W, r_E, th at every sample: analyze_log)
  stream_*  MonitorKernel.update in batches of 64 samples, decisions only (a live robot,
            a simulation)
Ratios are band / no band from the same rounds.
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
from drake_fdi.config import MonitorConfig  # noqa: E402
from drake_fdi.kernel import MonitorKernel  # noqa: E402

DATA = ROOT.parent / "shared" / "data" / "franka_panda_gaz2019"


def logs() -> dict:
    """name -> (plant, identified model, t, x, u)."""
    import panda_real_data

    arm = drake_fdi.build_arm_diagram(monitor=False).plant
    run = drake_fdi.simulate_arm(monitor=False)
    t, x, u = run.time, np.hstack([run["q"], run["v"]]), run["commanded_actuation"]
    prior = drake_fdi.EnergyModel.prior(arm, PAPER_FRICTION, mass_error=0.05, friction_error=0.2)
    out = {"arm": (arm, drake_fdi.identify_energy_model(arm, t, x, u, prior=prior), t, x, u)}
    if DATA.is_dir():
        panda, tp, xp, up, fp = panda_real_data.panda_log(DATA)
        model = drake_fdi.identify_energy_model(panda, tp, xp, up, friction=fp)
        out["panda"] = (panda, model, tp, xp, up)
    return out


def _stream(kernel, t, x, u):
    state = kernel.initial_state()
    for k in range(0, len(t), 64):
        kernel.update(state, t[k : k + 64], x[k : k + 64], u[k : k + 64])


def run(*, repeats: int) -> dict:
    cases = {}
    for name, (plant, model, t, x, u) in logs().items():
        for band, z in (("band", 3.0), ("no_band", 0.0)):
            kernel = MonitorKernel(
                plant, model, config=MonitorConfig(model_error_sigmas=z, model_error_covered=0.1)
            )
            cases[f"log_{name}_{band}"] = lambda k=kernel, t=t, x=x, u=u: k.run(t, x, u)
            cases[f"stream_{name}_{band}"] = lambda k=kernel, t=t, x=x, u=u: _stream(k, t, x, u)
        cases[f"_duration_{name}"] = float(t[-1] - t[0])
    durations = {k: cases.pop(k) for k in [k for k in cases if k.startswith("_duration_")]}
    times = {name: [] for name in cases}
    for i in range(repeats):
        for name, function in cases.items():
            start = time.perf_counter()
            function()
            times[name].append(time.perf_counter() - start)
        print(
            f"round {i + 1}/{repeats}: " + ", ".join(f"{k} {v[-1]:.3g} s" for k, v in times.items())
        )
    median = {name: statistics.median(v) for name, v in times.items()}
    per_second = {
        name: median[name] / durations[f"_duration_{name.split('_')[1]}"] for name in median
    }
    ratios = {
        name.replace("_band", ""): median[name] / median[name.replace("_band", "_no_band")]
        for name in median
        if name.endswith("_band") and not name.endswith("_no_band")
    }
    return {
        **environment(),
        "repeats": repeats,
        "times_s": times,
        "median_s": median,
        "wall_per_logged_s": per_second,
        "ratio_band_over_no_band": ratios,
    }


def main():
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--repeats", type=int, default=5)
    parser.add_argument(
        "--out", type=Path, default=Path(__file__).parent / "results" / "model_band.json"
    )
    args = parser.parse_args()
    summary = run(repeats=args.repeats)
    args.out.parent.mkdir(parents=True, exist_ok=True)
    args.out.write_text(json.dumps(summary, indent=2) + "\n")
    print(
        json.dumps(
            {k: summary[k] for k in ("wall_per_logged_s", "ratio_band_over_no_band")}, indent=1
        )
    )
    print(f"wrote {args.out}")


if __name__ == "__main__":
    main()
