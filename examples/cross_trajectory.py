"""Does an identified model hold on another motion? Identify on one trajectory, test on another.

    python examples/cross_trajectory.py --out out/cross_trajectory

For the paper's 2-link arm and the UR5 of example-robot-data (as it ships, massless
ee_link and tool0 included): a nominal run along an excitation trajectory designed by
drake_fdi.excitation.design_excitation and one along the robot's usual trajectory (the
paper's, Fig. 1; the UR5's test trajectory of tests/robots.py). The energy model is
identified from each run (prior: inertias 5 % and friction 20 % off) and its 1 s residual
evaluated on both. Also, for the UR5: the threshold calibrated on the other motion, and
the delay and magnitude of a 10 % loss of efficiency of the shoulder lift seen along the
usual trajectory. Writes cross_trajectory.json and cross_trajectory.png.
"""

import argparse
import dataclasses
import json
import re
import sys
import time
from pathlib import Path

import numpy as np
from pydrake.multibody.parsing import Parser
from pydrake.multibody.plant import AddMultibodyPlantSceneGraph
from pydrake.systems.framework import DiagramBuilder
from pydrake.trajectories import PiecewisePolynomial

import drake_fdi
from drake_fdi.arm import ARM_INITIAL_POSITION, PAPER_FRICTION, paper_trajectory
from drake_fdi.excitation import ExcitationConfig, design_excitation

_UR5_URDF = "cmeel.prefix/share/example-robot-data/robots/ur_description/urdf/ur5_robot.urdf"
#: The UR5 setup of tests/robots.py (PID gains for its light wrist, friction, home).
UR5_GAINS = drake_fdi.PidGains(
    kp=[2e3, 2e3, 2e3, 400, 400, 100],
    ki=[2e3, 2e3, 2e3, 400, 400, 100],
    kd=[100, 100, 60, 15, 15, 4],
)
UR5_FRICTION = drake_fdi.CoulombViscousFriction(coulomb=1.0, viscous=0.5)
UR5_HOME = np.array([0.0, -1.2, 1.4, -1.6, -1.5, 0.0])


def add_ur5(builder):
    """The UR5 of example-robot-data, visuals stripped, in ``builder`` (finalized)."""
    for entry in sys.path:
        path = Path(entry) / _UR5_URDF
        if path.is_file():
            break
    else:
        raise FileNotFoundError("ur5_robot.urdf not found: pip install example-robot-data")
    text = re.sub(r"<(visual|collision)\b.*?</\1>", "", path.read_text(), flags=re.S)
    plant, _ = AddMultibodyPlantSceneGraph(builder, 0.0)
    Parser(plant).AddModelsFromString(text, "urdf")
    plant.Finalize()
    return plant


def ur5_trajectory(duration: float = 10.0) -> PiecewisePolynomial:
    """Every joint moves around the home pose at its own frequency (tests/robots.py)."""
    t = np.linspace(0.0, duration, 401)
    amplitude = np.array([0.6, 0.4, 0.5, 0.6, 0.5, 0.8])
    frequency = np.array([0.13, 0.21, 0.17, 0.29, 0.23, 0.31])
    q = UR5_HOME[:, None] + amplitude[:, None] * (1 - np.cos(2 * np.pi * frequency[:, None] * t))
    return PiecewisePolynomial.CubicShapePreserving(t, q, zero_end_point_derivatives=True)


def _arm(builder):
    return drake_fdi.add_two_link_arm(builder, scene_graph=False)


#: Per robot: plant builder, PID gains, friction, rest pose, its usual trajectory and
#: that trajectory's duration (s).
ROBOTS = {
    "arm": (
        _arm,
        drake_fdi.PidGains(),
        PAPER_FRICTION,
        ARM_INITIAL_POSITION,
        paper_trajectory,
        20.0,
    ),
    "ur5": (add_ur5, UR5_GAINS, UR5_FRICTION, UR5_HOME, ur5_trajectory, 10.0),
}
USUAL = {"arm": "paper trajectory", "ur5": "UR5 test trajectory"}
#: The excitations of the study: as long as the usual trajectory, and no wider (the
#: paper's joints go 2.5 and 3.4 rad from the hanging pose; the UR5's 0.8-1.6 rad).
EXCITATIONS = {
    "arm": ExcitationConfig(duration=20.0, base_frequency=0.05, max_excursion=2.5),
    "ur5": ExcitationConfig(duration=10.0, base_frequency=0.1, max_excursion=1.0),
}


def simulate(robot: str, trajectory, duration: float, faults=()):
    """(t, x, u) of a run of ``robot`` tracking ``trajectory`` (continuous plant, RK3,
    logged at 1/1024 s, no monitor)."""
    make, gains, friction, *_ = ROBOTS[robot]
    builder = DiagramBuilder()
    plant = make(builder)
    handles = drake_fdi.build_tracking_diagram(
        builder,
        plant,
        trajectory=trajectory,
        gains=gains,
        friction=friction,
        faults=faults,
        monitor=False,
    )
    result = handles.simulate(duration)
    return result.time, np.hstack([result["q"], result["v"]]), result["commanded_actuation"]


def _stats(r) -> dict:
    return {"std": float(np.std(r)), "max": float(np.abs(r).max())}


def cross_trajectory(
    robot: str,
    *,
    config: ExcitationConfig | None = None,
    mass_error: float = 0.05,
    friction_error: float = 0.2,
    window: float = 1.0,
) -> dict:
    """Identifies ``robot`` ("arm" or "ur5") on an excitation and on its usual trajectory,
    and evaluates each model on both runs.

    Args:
        robot: "arm" or "ur5".
        config: the excitation's design (default ``EXCITATIONS[robot]``).
        mass_error: the prior's inertias are the URDF's × (1 + this).
        friction_error: the prior's friction is the true one × (1 + this).
        window: T (s) of the residual.

    Returns:
        Plain data: ``design`` (condition numbers, wall time), per training run
        ``models[name]`` (the report's held-out figures on its own run, the residual on
        every run, the identification's wall time and the log's condition number), the
        prior's residual per run; and (not plain data) ``residuals`` and ``logs`` for
        figures.
    """
    if robot not in ROBOTS:
        raise ValueError(f"robot must be one of {sorted(ROBOTS)}, got {robot!r}")
    make, _, friction, q0, usual, usual_duration = ROBOTS[robot]
    config = config or EXCITATIONS[robot]
    plant = make(DiagramBuilder())
    excitation = design_excitation(plant, config, q0=q0)
    logs = {
        "excitation": simulate(robot, excitation.trajectory(), config.duration),
        USUAL[robot]: simulate(robot, usual(), usual_duration),
    }
    prior = drake_fdi.EnergyModel.prior(
        plant, friction, mass_error=mass_error, friction_error=friction_error
    )
    out = {
        "robot": robot,
        "design": {
            "condition_number": excitation.condition_number,
            "random_start_condition_number": excitation.initial_condition_number,
            "structural_rank": excitation.structural_rank,
            "wall_time": excitation.wall_time,
            "config": vars(config),
        },
        "prior": {},
        "models": {},
        "residuals": {},
        "logs": logs,
    }
    for test, (t, x, u) in logs.items():
        r = drake_fdi.EnergyBalance(plant, prior).residual(t, x, u, window=window)
        out["prior"][test] = _stats(r[t >= t[0] + window])
        out["residuals"][("prior", test)] = r
    for train, log in logs.items():
        start = time.perf_counter()
        model = drake_fdi.identify_energy_model(plant, *log, prior=prior, window=window)
        wall = time.perf_counter() - start
        report = model.report
        entry = {
            "wall_time": wall,
            "heldout": report["heldout"],
            "condition_number": report["excitation"]["condition_number"],
            "rank": report["excitation"]["rank"],
            "on": {},
            "model": model,
        }
        for test, (t, x, u) in logs.items():
            r = drake_fdi.EnergyBalance(plant, model).residual(t, x, u, window=window)
            entry["on"][test] = _stats(r[t >= t[0] + window])
            out["residuals"][(train, test)] = r
        out["models"][train] = entry
    return out


def ur5_detection(study: dict, *, fraction: float = 0.10, onset: float = 5.0) -> dict:
    """For each UR5 model of ``study``: the threshold calibrated (margin 1.5) on the run it
    was not identified from, and the delay and magnitude of a loss of efficiency of the
    shoulder lift at ``onset`` along the UR5 test trajectory."""
    from drake_fdi.calibration import calibrate_threshold
    from drake_fdi.offline import analyze_log

    plant = add_ur5(DiagramBuilder())
    fault = drake_fdi.LossOfEfficiency(1, fraction, onset)
    faulty = simulate("ur5", ur5_trajectory(), onset + 1.0, faults=[fault])
    out = {}
    for train, entry in study["models"].items():
        other = next(name for name in study["logs"] if name != train)
        calibration = calibrate_threshold(
            plant, *study["logs"][other], model=entry["model"], margin=1.5
        )
        d = analyze_log(plant, *faulty, model=entry["model"], threshold=calibration).diagnosis
        magnitude = dict(zip(d.labels, d.magnitude, strict=True)).get("shoulder_lift_joint-f2")
        out[train] = {
            "calibrated_on": other,
            "floor": calibration.floor,
            "delay": None if d.detection_time is None else d.detection_time - onset,
            "magnitude": None if magnitude is None else float(magnitude),
            "status": getattr(d.status, "name", str(d.status)).lower(),
        }
    return out


def plot(studies, path) -> None:
    """|r_E| of every model along every run, one row per robot."""
    from matplotlib.figure import Figure

    fig = Figure(figsize=(11, 3.2 * len(studies)))
    axes = fig.subplots(len(studies), 2, squeeze=False)
    for row, study in zip(axes, studies, strict=True):
        names = list(study["logs"])
        for ax, test in zip(row, names, strict=True):
            t = study["logs"][test][0]
            shown = t >= t[0] + 1.0
            for k, train in enumerate(["prior", *names]):
                r = np.abs(study["residuals"][(train, test)][shown])
                label = "prior" if train == "prior" else f"identified on the {train}"
                ax.semilogy(t[shown], np.maximum(r, 1e-9), lw=0.8, color=f"C{k}", label=label)
            ax.set_title(f"{study['robot']}: along the {test}", fontsize=10)
            ax.set_ylabel("|r_E| (J), T = 1 s")
            ax.set_ylim(1e-8, 20)
            ax.grid(alpha=0.3, which="both")
            ax.legend(fontsize=7, loc="lower right")
        row[-1].set_xlabel("time (s)")
        row[0].set_xlabel("time (s)")
    fig.suptitle("Fault-free residual of models identified on one motion, along another")
    fig.tight_layout()
    fig.savefig(path, dpi=110)


def plain(study: dict) -> dict:
    """The study without its arrays and models (for JSON)."""
    models = {
        name: {k: v for k, v in entry.items() if k != "model"}
        for name, entry in study["models"].items()
    }
    return {
        **{k: v for k, v in study.items() if k not in ("residuals", "logs", "models")},
        "models": models,
    }


def main():
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--out", type=Path, default=Path("out/cross_trajectory"))
    parser.add_argument("--robots", nargs="+", default=["arm", "ur5"], choices=sorted(ROBOTS))
    parser.add_argument(
        "--iterations", type=int, default=None, help="SLSQP iterations of the design"
    )
    args = parser.parse_args()
    args.out.mkdir(parents=True, exist_ok=True)
    studies, results = [], []
    for robot in args.robots:
        config = EXCITATIONS[robot]
        if args.iterations is not None:
            config = dataclasses.replace(config, iterations=args.iterations)
        study = cross_trajectory(robot, config=config)
        result = plain(study)
        if robot == "ur5":
            result["detection"] = ur5_detection(study)
        studies.append(study)
        results.append(result)
        print(
            f"{robot}: excitation designed in {study['design']['wall_time']:.1f} s, condition "
            f"number {study['design']['random_start_condition_number']:.3g} -> "
            f"{study['design']['condition_number']:.3g}"
        )
        for train, entry in result["models"].items():
            cells = ", ".join(
                f"on the {test}: std {s['std']:.2g} J, max {s['max']:.2g} J"
                for test, s in entry["on"].items()
            )
            print(
                f"  identified on the {train} ({entry['wall_time']:.1f} s): held out std "
                f"{entry['heldout']['std']:.2g} J, max {entry['heldout']['max']:.2g} J; {cells}"
            )
        for test, s in result["prior"].items():
            print(f"  prior on the {test}: std {s['std']:.2g} J, max {s['max']:.2g} J")
        for train, d in result.get("detection", {}).items():
            seen = (
                "not seen"
                if d["delay"] is None
                else f"seen after {1e3 * d['delay']:.0f} ms, K = {d['magnitude']:.3f}"
            )
            print(
                f"  identified on the {train}, calibrated on the {d['calibrated_on']}: band "
                f"{d['floor']:.2g} J; 10 % loss of efficiency {seen}"
            )
    (args.out / "cross_trajectory.json").write_text(
        json.dumps(results, indent=2, default=float) + "\n"
    )
    plot(studies, args.out / "cross_trajectory.png")
    print(f"wrote {args.out}")


if __name__ == "__main__":
    main()
