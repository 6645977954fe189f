"""Identify the energy model of a real robot from one nominal run (the shared Panda run).

    python examples/panda_identification.py --data ../shared/data/franka_panda_gaz2019 \
        --out out/panda

The prior is the URDF of example-robot-data with the friction of Gaz et al. 2019 (the
residual of examples/panda_real_data.py). drake_fdi.identify_energy_model fits the 10
inertial parameters of every moving body and a Coulomb + viscous correction per joint on
the windowed energy balance, chooses the ridge weight by cross-validation on alternating
2 s blocks and keeps every body physically consistent. Writes the model (JSON), the
report and a figure of the residual before/after.
"""

from __future__ import annotations

import argparse
import json
import time
from pathlib import Path

import numpy as np
from panda_real_data import panda_log

import drake_fdi
from drake_fdi.model import EnergyModel


def identify(data: Path, *, window: float = 1.0, block: float = 2.0) -> dict:
    """The identified model, its report, the residuals before/after and the wall time."""
    plant, t, x, tau, friction = panda_log(data)
    start = time.perf_counter()
    model = drake_fdi.identify_energy_model(
        plant, t, x, tau, friction=friction, window=window, block=block
    )
    wall = time.perf_counter() - start
    # Held out: on each block, the residual of the fold model not fitted to it.
    fold_residuals = [
        drake_fdi.EnergyBalance(plant, m).residual(t, x, tau, window=window) for m in model.folds
    ]
    parity = (np.floor((t - t[0]) / block) % 2).astype(int)
    heldout = np.where(parity == 0, fold_residuals[1], fold_residuals[0])
    residuals = {
        "URDF + Gaz friction": drake_fdi.EnergyBalance(
            plant, EnergyModel.of_plant(plant, friction)
        ).residual(t, x, tau, window=window),
        "identified, held out": heldout,
    }
    return dict(model=model, t=t, residuals=residuals, wall_time=wall, block=block)


def main():
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--data", type=Path, default=Path("../shared/data/franka_panda_gaz2019"))
    parser.add_argument("--out", type=Path, default=Path("out/panda"))
    args = parser.parse_args()
    result = identify(args.data)
    import matplotlib

    matplotlib.use("Agg")
    from drake_fdi.plotting import plot_identification

    args.out.mkdir(parents=True, exist_ok=True)
    model = result["model"]
    model.save(args.out / "panda_model.json")
    (args.out / "panda_identification.json").write_text(
        json.dumps({**model.report, "wall_time_s": result["wall_time"]}, indent=2, default=float)
        + "\n"
    )
    plot_identification(
        result["t"],
        result["residuals"],
        block=result["block"],
        path=args.out / "panda_identification.png",
        title="Panda, fault-free: 1 s residual of the URDF model and, on each "
        "2 s block, of the model fitted to the other blocks",
    )
    for k, fold in enumerate(model.report["folds"]):
        print(
            f"fold {k}: held-out std {fold['heldout_std']:.3f} J, max {fold['heldout_max']:.3f} J"
            f" (prior: std {fold['prior_heldout_std']:.3f} J, max "
            f"{fold['prior_heldout_max']:.3f} J)"
        )
    print(f"identified in {result['wall_time']:.1f} s; wrote {args.out}")


if __name__ == "__main__":
    main()
