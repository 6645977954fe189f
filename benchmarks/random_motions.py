"""Decisions on motions nobody tuned for: campaigns on seeded random motions of a robot of
example-robot-data as it ships, commissioned on each motion with the defaults.

    python benchmarks/random_motions.py --robot ur5 --motions 8 --runs 40 \
        --out /tmp/random_motions

For each motion seed 1..M: a campaign of R runs (half nominal, half a 10 % loss of
efficiency on a random joint at an onset in 3-8 s, good encoders, the observer beside the
energy residual), its base's trajectory ``!RandomWaypoints {seed: k}``, commissioned on
that motion (identification run + 3 calibration runs, 1 % false alarms per run). Writes
``benchmarks/results/random_motions_<robot>.json``: per motion and pooled, for the energy
residual, the observer and the two combined, the false alarms (count, nominal runs, the
Clopper-Pearson 95 % bound), detections within 1 s and right isolations (counts), the
observer's verdict sizes, the predicted false-alarm rate, and whether any verdict holds a
magnitude its kind forbids; and the worst motion. The campaigns' folders stay in --out.
"""

from __future__ import annotations

import argparse
import json
import shutil
import sysconfig
import time
from pathlib import Path

from _environment import environment

ROBOTS = {
    "ur5": {
        "urdf": "ur_description/urdf/ur5_robot.urdf",
        "robot": "    model: ur5_robot.urdf\n"
        "    q0: {shoulder_lift_joint: -1.2, elbow_joint: 1.4, wrist_1_joint: -1.6, "
        "wrist_2_joint: -1.5}\n",
    },
    "panda": {
        "urdf": "panda_description/urdf/panda.urdf",
        "robot": "    model: panda.urdf\n"
        "    joints: [panda_joint1, panda_joint2, panda_joint3, panda_joint4, panda_joint5, "
        "panda_joint6, panda_joint7]\n"
        "    q0: {panda_joint2: -0.785, panda_joint4: -2.356, panda_joint6: 1.571, "
        "panda_joint7: 0.785}\n",
    },
}

TEMPLATE = """\
runs: {runs}
nominal_share: 0.5
faults: {{efficiency: [0.1, 0.1]}}
actuators: []
onset: [3.0, 8.0]
deadline: 1.0
seed: {seed}
commissioning:
  prior_mass_error: 0.05
  prior_friction_error: 0.2
  identification: {{seed: 101}}
  calibration: {{seed: 300}}
  balances: {balances}
base:
  duration: 10.0
  robot:
{robot}  trajectory: !RandomWaypoints {{seed: {seed}, count: 5, duration: 10.0}}
  controller: !InverseDynamicsGains {{kp: [400.0], kd: [40.0]}}
  friction: {{coulomb: [1.0], viscous: [0.5]}}
  sensing:
    rate: 1000.0
    ticks_per_revolution: 262144
    position_noise: 1.0e-05
    torque_noise: 0.1
    controller_cutoff: 100.0
    monitor_cutoff: 10.0
  monitor:
    isolator: {{horizon: 2.0, parsimony: {parsimony}}}
    observe: true
"""


def robot_file(relative: str) -> Path:
    """A URDF of the installed example-robot-data package."""
    root = Path(sysconfig.get_paths()["purelib"]) / "cmeel.prefix/share/example-robot-data/robots"
    path = root / relative
    if not path.is_file():
        raise SystemExit(f"needs example-robot-data ({path}): pip install example-robot-data")
    return path


def counts(metrics: dict) -> dict:
    """The counts behind one method's rates in a campaign's metrics."""
    faulty = metrics["faulty_runs"]
    detected = round(metrics["detection_rate"] * faulty) if faulty else 0
    delays = len(metrics["delays"])  # detected at or after the onset
    right = round((metrics["isolation_accuracy"] or 0.0) * delays)
    return {
        "nominal_runs": metrics["nominal_runs"],
        "nominal_alarms": metrics["nominal_alarms"],
        "faulty_runs": faulty,
        "detected_within_deadline": detected,
        "detected_after_onset": delays,
        "isolated_right": right,
    }


def verdict_facts(folder: Path) -> dict:
    """Over every record: how many patterns the observer's verdicts name, and every
    magnitude outside its kind's admissible set (f2 above 1, any below 0)."""
    sizes: dict[int, int] = {}
    inadmissible = []
    for path in sorted((folder / "runs").glob("*.json")):
        record = json.loads(path.read_text())
        for which in ("diagnosis", "observer_diagnosis"):
            d = record.get(which) or {}
            for label, k, on in zip(
                d.get("labels", ()), d.get("magnitude", ()), d.get("isolated", ()), strict=False
            ):
                if on and (k < 0 or (label.endswith("-f2") and k > 1 + 1e-9)):
                    inadmissible.append({"run": path.name, "which": which, label: k})
        d = record.get("observer_diagnosis") or {}
        if record.get("fault") and d.get("detection_time") is not None:
            n = int(sum(bool(i) for i in d.get("isolated", ())))
            sizes[n] = sizes.get(n, 0) + 1
    return {"observer_patterns_named": sizes, "inadmissible": inadmissible}


def clopper_pearson_upper(k: int, n: int) -> float | None:
    from scipy.stats import beta

    return None if not n else (1.0 if k >= n else float(beta.ppf(0.95, k + 1, n - k)))


def main():
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--robot", choices=sorted(ROBOTS), default="ur5")
    parser.add_argument("--motions", type=int, default=8)
    parser.add_argument("--first-seed", type=int, default=1)
    parser.add_argument("--runs", type=int, default=40)
    parser.add_argument("--workers", type=int, default=2)
    parser.add_argument("--balances", default="energy,momentum")
    parser.add_argument(
        "--parsimony", type=float, default=0.0, help="IsolatorConfig.parsimony of the runs"
    )
    parser.add_argument("--out", type=Path, default=Path("/tmp/random_motions"))
    parser.add_argument("--results", type=Path, default=None)
    args = parser.parse_args()
    from drake_fdi.campaign import loads_campaign, run_campaign

    spec = ROBOTS[args.robot]
    balances = "[" + ", ".join(args.balances.split(",")) + "]"
    motions, start = [], time.perf_counter()
    for seed in range(args.first_seed, args.first_seed + args.motions):
        folder = args.out / f"{args.robot}-{seed}"
        folder.mkdir(parents=True, exist_ok=True)
        shutil.copy(robot_file(spec["urdf"]), folder)
        text = TEMPLATE.format(
            runs=args.runs,
            seed=seed,
            robot=spec["robot"],
            balances=balances,
            parsimony=args.parsimony,
        )
        (folder / "campaign.yaml").write_text(text)
        config = loads_campaign(text, base_directory=str(folder))
        began = time.perf_counter()
        metrics = run_campaign(config, folder / "out", workers=args.workers, progress=False)
        full = {
            method: json.loads((folder / "out" / method / "metrics.json").read_text())
            for method in ("observer", "combined")
        }
        commissioning = json.loads(
            (folder / "out" / "commissioning" / "commissioning.json").read_text()
        )
        entry = {
            "seed": seed,
            "wall_time": time.perf_counter() - began,
            "predicted_rate": commissioning.get("predicted_rate"),
            "predicted_rate_interval": commissioning.get("predicted_rate_interval"),
            "floor": commissioning["floor"],
            "energy": counts(metrics),
            "observer": counts(full["observer"]),
            "combined": counts(full["combined"]),
            **verdict_facts(folder / "out"),
        }
        motions.append(entry)
        print(json.dumps(entry), flush=True)
    pooled = {}
    for method in ("energy", "observer", "combined"):
        total = {k: sum(m[method][k] for m in motions) for k in motions[0][method]}
        total["false_alarm_upper_95"] = clopper_pearson_upper(
            total["nominal_alarms"], total["nominal_runs"]
        )
        pooled[method] = total

    def isolation(m):
        c = m["combined"]
        return c["isolated_right"] / c["detected_after_onset"] if c["detected_after_onset"] else 0

    worst = min(motions, key=isolation)
    out = {
        "robot": args.robot,
        "runs_per_motion": args.runs,
        "balances": args.balances.split(","),
        "parsimony": args.parsimony,
        "motions": motions,
        "pooled": pooled,
        "worst_motion_by_combined_isolation": worst["seed"],
        "wall_time": time.perf_counter() - start,
        **environment(),
    }
    path = args.results or Path(__file__).parent / "results" / f"random_motions_{args.robot}.json"
    path.write_text(json.dumps(out, indent=1) + "\n")
    print(f"wrote {path}")


if __name__ == "__main__":
    main()
