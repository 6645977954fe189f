"""How well does it work? The README's campaigns: two sensing profiles of the paper's arm.

    python examples/campaign_profiles.py --out out/profiles [--runs 200] [--workers 2]

For each profile (good encoders: 2^18 ticks/rev, σ = 1e-5 rad; noisy encoders: σ = 1e-4
rad; both at 1 kHz with the velocity differenced from the measured positions and a
torque noise of 0.5 N m, 0.5 % of the arm's largest control torque):

1. commissioning: a nominal run, as the monitor would see it (measured, filtered), and
   the monitor's model identified from it, starting from a prior with masses +5 % and
   friction +20 % off (drake_fdi.identify_energy_model);
2. calibration: a second nominal run (another noise seed) sets the energy threshold's
   floor to 1.5 × its largest |r_E| (drake_fdi.calibrate_threshold) and the momentum
   observer's per-joint thresholds to 1.5 × its largest |r_i|
   (drake_fdi.calibrate_observer_thresholds);
3. the campaign: half nominal runs, half with one loss of efficiency on a random joint at
   a random onset in 5–15 s (good: 5 %; noisy: 2–40 %, log-uniform), each with its own
   noise seed, on Dask, the energy monitor and the momentum observer on the same runs;
   metrics and figures per profile and method (DIR/observer/), and for the noisy
   profile the smallest loss detected within 1 s in ≥ 95 % of the runs at ≤ 1 % false
   alarms.
"""

import argparse
import json
from pathlib import Path

import numpy as np

import drake_fdi
from drake_fdi.arm import PAPER_FRICTION
from drake_fdi.campaign import load_campaign, run_campaign
from drake_fdi.model import scaled_inertia_context
from drake_fdi.sensing import SensingConfig

PROFILES = {
    "good_encoders": dict(position_noise=1e-5, faults="efficiency: [0.05, 0.05]"),
    "noisy_encoders": dict(position_noise=1e-4, faults="efficiency: [0.02, 0.4]"),
}
TORQUE_NOISE = 0.5  # N m


def measured(result):
    return (
        result.time,
        np.hstack([result["q_measured"], result["v_measured"]]),
        result["actuation_measured"],
    )


def prepare(profile: str, folder: Path) -> dict:
    """Commission (identify) and calibrate the monitor of ``profile``; returns the
    calibration (energy floor, observer thresholds)."""
    sensing = SensingConfig(
        position_noise=PROFILES[profile]["position_noise"], torque_noise=TORQUE_NOISE
    )
    plant = drake_fdi.build_arm_diagram(monitor=False).plant
    commissioning = drake_fdi.simulate_arm(monitor=False, sensing=sensing, seed=101)
    model = drake_fdi.identify_energy_model(
        plant,
        *measured(commissioning),
        friction=PAPER_FRICTION.scaled(1.2),
        prior=scaled_inertia_context(plant, 1.05),
    )
    model.save(folder / "model.json")
    second = drake_fdi.simulate_arm(monitor=False, sensing=sensing, seed=300)
    calibration = drake_fdi.calibrate_threshold(plant, *measured(second), model=model, margin=1.5)
    thresholds = drake_fdi.calibrate_observer_thresholds(
        plant, *measured(second), model=model, margin=1.5
    )
    record = {
        "identification_folds": model.report["folds"],
        "floor": calibration.floor,
        "calibration_max": calibration.covered,
        "observer_thresholds": thresholds,
    }
    (folder / "commissioning.json").write_text(json.dumps(record, indent=1) + "\n")
    return record


def config_text(profile: str, calibration: dict, runs: int) -> str:
    p = PROFILES[profile]
    floor = calibration["floor"]
    thresholds = ", ".join(f"{th:.6g}" for th in calibration["observer_thresholds"])
    return f"""\
runs: {runs}
nominal_share: 0.5
faults: {{{p["faults"]}}}
actuators: [0, 1]
onset: [5.0, 15.0]
deadline: 1.0
seed: 2026
base:
  duration: 20.0
  sensing: {{rate: 1000.0, ticks_per_revolution: 262144, position_noise: {p["position_noise"]},
            torque_noise: {TORQUE_NOISE}, controller_cutoff: 100.0, monitor_cutoff: 10.0}}
  model: {{identified: model.json}}
  monitor: {{floor: {floor:.6g}, detector: {{localization: sampled}}, isolator: {{horizon: 2.0}},
            observe: true,
            observer: {{joint_thresholds: [{thresholds}], horizon: 2.0}}}}
"""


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
    args = parser.parse_args()
    import matplotlib

    matplotlib.use("Agg")
    for profile in args.profiles:
        folder = args.out / profile
        folder.mkdir(parents=True, exist_ok=True)
        commissioning = folder / "commissioning.json"
        calibration = (
            json.loads(commissioning.read_text())
            if commissioning.is_file()
            else prepare(profile, folder)
        )
        (folder / "campaign.yaml").write_text(config_text(profile, calibration, args.runs))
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
            "calibration": calibration,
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
