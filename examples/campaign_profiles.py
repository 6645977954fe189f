"""How well does it work? The campaigns of docs/campaigns.md: two sensing profiles of the arm.

    python examples/campaign_profiles.py --out out/profiles [--runs 200] [--workers 2]
        [--bands constant|motion]

For each profile (good encoders: 2^18 ticks/rev, σ = 1e-5 rad; noisy encoders: σ = 1e-4
rad; both at 1 kHz with the velocity differenced from the measured positions and a
torque noise of 0.5 N m, 0.5 % of the arm's largest control torque), one campaign whose
config says how its monitor is commissioned (drake_fdi.campaign.CommissioningConfig):

1. commissioning: a nominal run, as the monitor would see it (measured, filtered), and
   the monitor's model identified from it, starting from a prior with masses +5 % and
   friction +20 % off;
2. calibration: three more nominal runs (other noise seeds) set the energy threshold's
   floor and the momentum observer's per-joint thresholds to 1.5 × their largest
   fault-free value;
3. the runs: half nominal, half with one loss of efficiency on a random joint at a
   random onset in 5–15 s (good: 5 %; noisy: 2–40 %, log-uniform), each with its own
   noise seed, on Dask, the energy monitor and the momentum observer on the same runs;
   metrics and figures per profile and method (DIR/observer/), and for the noisy
   profile the smallest loss detected within 1 s in ≥ 95 % of the runs at ≤ 1 % false
   alarms.

The good-encoder profile is ``drake-fdi campaign --print-config``.
"""

import argparse
import json
from pathlib import Path

import numpy as np

from drake_fdi.campaign import EXAMPLE_CONFIG, load_campaign, run_campaign

PROFILES = {
    "good_encoders": dict(position_noise=1e-5, efficiency="[0.05, 0.05]"),
    "noisy_encoders": dict(position_noise=1e-4, efficiency="[0.02, 0.4]"),
}


def config_text(profile: str, runs: int, bands: str = "constant") -> str:
    """The campaign of ``profile``: the good-encoder one with constant bands is
    ``--print-config``'s."""
    p = PROFILES[profile]
    text = EXAMPLE_CONFIG.replace("runs: 200", f"runs: {runs}")
    text = text.replace("bands: constant ", f"bands: {bands} ")
    text = text.replace("efficiency: [0.05, 0.05]", f"efficiency: {p['efficiency']}")
    return text.replace("position_noise: 1.0e-05", f"position_noise: {p['position_noise']:.1e}")


def smallest_detected(
    records_dir: Path,
    *,
    method: str = "energy",
    far: float = 0.01,
    share: float = 0.95,
    deadline: float = 1.0,
) -> dict:
    """The threshold with ≤ ``far`` false alarms and, at it, the detection rate per
    magnitude bin; the smallest magnitude bin detected in ≥ ``share`` of the runs."""
    from drake_fdi.campaign import RunRecord
    from drake_fdi.metrics import method_view

    records = [RunRecord.from_json(p.read_text()) for p in sorted(records_dir.glob("run-*.json"))]
    ok = [v for v in method_view(records, method) if v.record.ok]
    nominal = sorted(float(np.nanmax(np.abs(v.residual))) for v in ok if v.record.fault is None)
    allowed = int(np.floor(far * len(nominal)))
    th = nominal[-1 - allowed] if len(nominal) > allowed else 0.0  # alarms above th only
    edges = np.geomspace(0.02, 0.4, 9)
    bins = []
    for lo, hi in zip(edges[:-1], edges[1:], strict=True):
        hits = []
        for v in ok:
            f = v.record.fault
            if f is None or not lo <= f.size < hi:
                continue
            t, res = v.time, np.abs(v.residual)
            before = res[t < f.start]
            within = res[(t >= f.start) & (t <= f.start + deadline)]
            hits.append(bool((before.max() if len(before) else 0) <= th < within.max()))
        bins.append(
            {
                "magnitude": [float(lo), float(hi)],
                "runs": len(hits),
                "detection_rate": float(np.mean(hits)) if hits else None,
            }
        )
    good = [b for b in bins if b["detection_rate"] is not None and b["detection_rate"] >= share]
    return {
        "false_alarm_target": far,
        "threshold": th,
        "bins": bins,
        "smallest_magnitude_bin": good[0]["magnitude"] if good else None,
    }


def main():
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--out", type=Path, default=Path("out/profiles"))
    parser.add_argument("--runs", type=int, default=200)
    parser.add_argument("--workers", type=int, default=2)
    parser.add_argument("--profiles", nargs="*", default=list(PROFILES))
    parser.add_argument(
        "--bands",
        choices=("constant", "motion"),
        default="constant",
        help="the commissioned bands: constant, or following the motion",
    )
    args = parser.parse_args()
    import matplotlib

    matplotlib.use("Agg")
    for profile in args.profiles:
        folder = args.out / profile
        folder.mkdir(parents=True, exist_ok=True)
        (folder / "campaign.yaml").write_text(config_text(profile, args.runs, args.bands))
        config = load_campaign(folder / "campaign.yaml")
        metrics = run_campaign(
            config, folder, workers=args.workers, config_text=(folder / "campaign.yaml").read_text()
        )
        keys = (
            "runs",
            "failed",
            "false_alarm_rate",
            "detection_rate",
            "delay_median",
            "delay_p95",
            "isolation_accuracy",
            "identification_error",
        )
        summary = {
            "energy": {k: metrics.get(k) for k in keys},
            "observer": metrics.get("observer"),
            "commissioning": json.loads(
                (folder / "commissioning" / "commissioning.json").read_text()
            ),
        }
        if profile == "noisy_encoders":
            summary["operating_point"] = {
                method: smallest_detected(folder / "runs", method=method)
                for method in ("energy", "observer")
            }
        (folder / "summary.json").write_text(json.dumps(summary, indent=1) + "\n")
        print(profile, json.dumps(summary, indent=1))


if __name__ == "__main__":
    main()
