"""drake_fdi: energy-based actuator fault detection, isolation and identification.

Drake blocks implementing the energetic FDI method for robot manipulators: the energy
residual (eqs. 15–16), an adaptive threshold (18)–(19), the decision (17), and the
correlation-based isolation and identification (20)–(25). See README.md.
"""

from drake_fdi.arm import (
    ARM_INITIAL_POSITION,
    ARM_PARAMETERS,
    PAPER_DURATION,
    PAPER_FAULT_START,
    PAPER_FRICTION,
    add_two_link_arm,
    arm_gravity,
    arm_mass_matrix,
    models_dir,
    paper_trajectory,
    two_link_arm_urdf,
    velocity_profile_trajectory,
)
from drake_fdi.detection import FaultDetector, crossing_time
from drake_fdi.energy import EnergyBalance, EnergyResidual
from drake_fdi.faults import (
    FAULT_KINDS,
    FaultInjector,
    IncreasedResistance,
    LockedJoint,
    LossOfEfficiency,
    Vibration,
    make_fault,
)
from drake_fdi.friction import (
    DEFAULT_VELOCITY_TOLERANCE,
    CoulombViscousFriction,
    JointFriction,
    SigmoidFriction,
    smooth_sign,
)
from drake_fdi.isolation import STATUS_NAMES, FaultIsolator, FaultPatterns, isolability
from drake_fdi.scenario import (
    DEFAULT_LOG_PERIOD,
    ArmDiagram,
    MonitorConfig,
    PidGains,
    SimulationResult,
    add_energy_monitor,
    build_arm_diagram,
    default_simulator_config,
    scaled_inertia_context,
    simulate_arm,
)
from drake_fdi.threshold import EnergyThreshold, relative_uncertainty_bounds

__version__ = "0.1.0"

__all__ = [
    "ARM_INITIAL_POSITION",
    "ARM_PARAMETERS",
    "DEFAULT_LOG_PERIOD",
    "DEFAULT_VELOCITY_TOLERANCE",
    "FAULT_KINDS",
    "PAPER_DURATION",
    "PAPER_FAULT_START",
    "PAPER_FRICTION",
    "ArmDiagram",
    "EnergyBalance",
    "EnergyResidual",
    "EnergyThreshold",
    "FaultDetector",
    "FaultIsolator",
    "FaultPatterns",
    "STATUS_NAMES",
    "SigmoidFriction",
    "isolability",
    "MonitorConfig",
    "add_energy_monitor",
    "crossing_time",
    "relative_uncertainty_bounds",
    "scaled_inertia_context",
    "CoulombViscousFriction",
    "FaultInjector",
    "IncreasedResistance",
    "JointFriction",
    "LockedJoint",
    "LossOfEfficiency",
    "PidGains",
    "SimulationResult",
    "Vibration",
    "add_two_link_arm",
    "arm_gravity",
    "arm_mass_matrix",
    "build_arm_diagram",
    "default_simulator_config",
    "make_fault",
    "models_dir",
    "paper_trajectory",
    "simulate_arm",
    "smooth_sign",
    "two_link_arm_urdf",
    "velocity_profile_trajectory",
]
