"""drake_fdi: energy-based actuator fault detection, isolation and identification.

Drake blocks implementing the energetic FDI method for robot manipulators, one stage a
module, in the order of the pipeline:

==================  =============================================================
module              stage
==================  =============================================================
``arm``             the paper's 2-link arm: model, closed-form dynamics, trajectory
``robot``           RobotConfig: the arm or a URDF/SDF robot as a MultibodyPlant
``trajectories``    the reference a robot tracks: the paper's, waypoints, excitation
``friction``        joint friction models, eq. (2) (pure)
``joint_friction``  JointFriction: a friction model applied to a MultibodyPlant
``faults``          the faults, eqs. (11)–(14), as plain dataclasses (pure)
``injector``        FaultInjector: faults added to the plant's actuation, eq. (10)
``sensing``         encoders, noise, velocity from measured positions, sampling
``energy``          EnergyBalance (on logs) and EnergyResidual, eqs. (6), (15)–(16)
``momentum``        MomentumBalance: the momentum balance (kernel of the observer)
``observer``        MomentumObserver and ObserverDiagnoser: the momentum observer
``threshold``       EnergyThreshold, eqs. (18)–(19) corrected
``detection``       FaultDetector, eq. (17)
``patterns``        FaultPatterns, eqs. (20)–(22)
``isolation``       FaultIsolator and isolability, eqs. (23)–(25), Remark 2
``diagnosis``       Status and Diagnosis: what the monitor concludes (pure)
``config``          DetectorConfig, IsolatorConfig, ObserverConfig, MonitorConfig (pure)
``kernel``          MonitorKernel: the sampled monitor's computation on batches
``sampled``         SampledMonitor and MonitorFeed: the kernel fed by a simulation
``model``           the monitor's model of a plant (inertias, friction)
``regressor``       EnergyRegressor: E = Y(q, q̇)·π, exact, batched
``identification``  identify_energy_model: the model from a nominal log
``uncertainty``     ModelUncertainty: an identified model's predicted error along a motion
``excitation``      design_excitation: a motion that excites the model's parameters
``calibration``     thresholds from nominal data
``monitor``         MonitorConfig and add_energy_monitor: the chain on any plant
``experiment``      build_tracking_diagram, build_arm_diagram, simulate_arm
``results``         SimulationResult (pure)
``scenario``        Scenario: one run as typed dataclasses, YAML
``offline``         analyze_log: the whole pipeline on a recorded log
``logs``            log files (.npz, CSV) and URDF robots for the command line
``replay``          write_replay: a Meshcat replay of a run as one HTML file
``runs``            simulate_scenarios: many Scenarios on the campaign's executors
``parallel``        deprecated: the paper's runs as dicts (use ``runs``)
``lcm_messages``    a robot's LCM status messages <-> samples; the verdict message
``live``            LiveMonitor: the kernel on a running robot's LCM stream
``player``          a recorded log played as LCM status messages, faults injected
``campaign``        Monte Carlo campaigns on Dask, resumable; ``metrics`` their FDI metrics
``paper``           the paper's constants and the reproduction of Section IV
``plotting``        figures; ``cli`` the ``drake-fdi`` command
==================  =============================================================

This package re-exports the blocks, their configs (and every type a config's fields
take), the entry points and their results below; constants (e.g.
``drake_fdi.arm.PAPER_FRICTION``) and helpers stay in their modules. Attributes
are imported on first use, so ``import drake_fdi`` does not load Drake until a block is
needed.
"""

from __future__ import annotations

from typing import TYPE_CHECKING

from drake_fdi._lazy import lazy_exports

__version__ = "0.3.0"

#: Public name -> the module of this package that defines it (imported on first use).
_EXPORTS = {
    "CoulombViscousFriction": "friction",
    "CorrectedFriction": "friction",
    "SigmoidFriction": "friction",
    "JointFriction": "joint_friction",
    "IncreasedResistance": "faults",
    "LossOfEfficiency": "faults",
    "LockedJoint": "faults",
    "Vibration": "faults",
    "make_fault": "faults",
    "FaultInjector": "injector",
    "EnergyBalance": "energy",
    "EnergyResidual": "energy",
    "EnergyThreshold": "threshold",
    "relative_uncertainty_bounds": "threshold",
    "DetectorConfig": "config",
    "FaultDetector": "detection",
    "FaultPatterns": "patterns",
    "FaultIsolator": "isolation",
    "IsolatorConfig": "config",
    "isolability": "isolation",
    "CombinedDiagnosis": "diagnosis",
    "Diagnosis": "diagnosis",
    "combine_diagnoses": "diagnosis",
    "Status": "diagnosis",
    "KernelRun": "kernel",
    "MonitorKernel": "kernel",
    "ThresholdModel": "kernel",
    "MonitorFeed": "sampled",
    "SampledMonitor": "sampled",
    "EnergyRegressor": "regressor",
    "EnergyModel": "model",
    "identify_energy_model": "identification",
    "Excitation": "excitation",
    "ExcitationConfig": "excitation",
    "design_excitation": "excitation",
    "ThresholdCalibration": "calibration",
    "calibrate_threshold": "calibration",
    "calibrate_threshold_on_runs": "calibration",
    "calibrate_observer_thresholds_on_runs": "calibration",
    "calibrate_observer_thresholds": "calibration",
    "MomentumBalance": "momentum",
    "MomentumObserver": "observer",
    "ObserverConfig": "config",
    "ObserverDiagnoser": "observer",
    "add_momentum_observer": "observer",
    "write_replay": "replay",
    "LiveMonitor": "live",
    "simulate_scenarios": "runs",
    "CampaignConfig": "campaign",
    "CommissioningConfig": "campaign",
    "NominalRun": "campaign",
    "RunRecord": "campaign",
    "load_campaign": "campaign",
    "loads_campaign": "campaign",
    "run_campaign": "campaign",
    "write_metrics": "campaign",
    "compute_metrics": "metrics",
    "analyze_log": "offline",
    "EnergyMonitor": "monitor",
    "MonitorConfig": "config",
    "add_energy_monitor": "monitor",
    "add_two_link_arm": "arm",
    "RobotConfig": "robot",
    "PaperTrajectory": "trajectories",
    "Waypoints": "trajectories",
    "RandomWaypoints": "trajectories",
    "ExperimentDiagram": "experiment",
    "InverseDynamicsGains": "experiment",
    "PidGains": "experiment",
    "build_arm_diagram": "experiment",
    "build_tracking_diagram": "experiment",
    "default_simulator_config": "experiment",
    "simulate_arm": "experiment",
    "SimulationResult": "results",
    "SimulationError": "results",
    "SensingConfig": "sensing",
    "FrictionConfig": "scenario",
    "ModelConfig": "scenario",
    "Scenario": "scenario",
    "dump_scenario": "scenario",
    "load_scenario": "scenario",
    "loads_scenario": "scenario",
    "simulate_scenario": "scenario",
}

__all__ = sorted(_EXPORTS)


__getattr__, __dir__ = lazy_exports("drake_fdi", _EXPORTS, globals())


if TYPE_CHECKING:  # for type checkers and IDEs; at run time the imports are lazy
    from drake_fdi.arm import add_two_link_arm
    from drake_fdi.calibration import (
        ThresholdCalibration,
        calibrate_observer_thresholds,
        calibrate_observer_thresholds_on_runs,
        calibrate_threshold,
        calibrate_threshold_on_runs,
    )
    from drake_fdi.campaign import (
        CampaignConfig,
        CommissioningConfig,
        NominalRun,
        RunRecord,
        load_campaign,
        loads_campaign,
        run_campaign,
        write_metrics,
    )
    from drake_fdi.config import DetectorConfig, IsolatorConfig, MonitorConfig, ObserverConfig
    from drake_fdi.detection import FaultDetector
    from drake_fdi.diagnosis import CombinedDiagnosis, Diagnosis, Status, combine_diagnoses
    from drake_fdi.energy import EnergyBalance, EnergyResidual
    from drake_fdi.excitation import Excitation, ExcitationConfig, design_excitation
    from drake_fdi.experiment import (
        ExperimentDiagram,
        InverseDynamicsGains,
        PidGains,
        build_arm_diagram,
        build_tracking_diagram,
        default_simulator_config,
        simulate_arm,
    )
    from drake_fdi.faults import (
        IncreasedResistance,
        LockedJoint,
        LossOfEfficiency,
        Vibration,
        make_fault,
    )
    from drake_fdi.friction import CorrectedFriction, CoulombViscousFriction, SigmoidFriction
    from drake_fdi.identification import identify_energy_model
    from drake_fdi.injector import FaultInjector
    from drake_fdi.isolation import FaultIsolator, isolability
    from drake_fdi.joint_friction import JointFriction
    from drake_fdi.kernel import KernelRun, MonitorKernel, ThresholdModel
    from drake_fdi.live import LiveMonitor
    from drake_fdi.metrics import compute_metrics
    from drake_fdi.model import EnergyModel
    from drake_fdi.momentum import MomentumBalance
    from drake_fdi.monitor import EnergyMonitor, add_energy_monitor
    from drake_fdi.observer import (
        MomentumObserver,
        ObserverDiagnoser,
        add_momentum_observer,
    )
    from drake_fdi.offline import analyze_log
    from drake_fdi.patterns import FaultPatterns
    from drake_fdi.regressor import EnergyRegressor
    from drake_fdi.replay import write_replay
    from drake_fdi.results import SimulationError, SimulationResult
    from drake_fdi.robot import RobotConfig
    from drake_fdi.runs import simulate_scenarios
    from drake_fdi.sampled import MonitorFeed, SampledMonitor
    from drake_fdi.scenario import (
        FrictionConfig,
        ModelConfig,
        Scenario,
        dump_scenario,
        load_scenario,
        loads_scenario,
        simulate_scenario,
    )
    from drake_fdi.sensing import SensingConfig
    from drake_fdi.threshold import EnergyThreshold, relative_uncertainty_bounds
    from drake_fdi.trajectories import PaperTrajectory, RandomWaypoints, Waypoints
