"""The draws of a campaign's runs: run i's Scenario from ``(seed, i)`` alone."""

import functools
from dataclasses import replace

import numpy as np

from drake_fdi.faults import SIZE_FIELDS, make_fault
from drake_fdi.scenario import Scenario

__all__ = ["RESIDUAL_PERIOD", "actuator_choices", "num_actuators", "run_spec"]

#: Period (s) at which a run's residual and threshold are kept for the ROC.
RESIDUAL_PERIOD = 1.0 / 64.0


def actuator_choices(config) -> list[int]:
    """The actuators a fault of ``config`` may hit: ``config.actuators``, or every one of
    the robot's.

    Args:
        config: a :class:`~drake_fdi.campaign.CampaignConfig` (its ``actuators``, and
            ``base.robot`` when they are empty).
    """
    if config.actuators:
        return list(config.actuators)
    return list(range(num_actuators(config.base.robot)))


def num_actuators(robot) -> int:
    """The number of actuators of the :class:`~drake_fdi.robot.RobotConfig` ``robot``
    (one per tracked joint; its plant is built once per process).

    Args:
        robot: the robot config: the paper's arm is counted without a plant; another
            robot's plant is built from its ``model``, ``model_data``, ``base`` and
            ``joints`` (the last 8 counts are cached).
    """
    return _num_actuators(robot.model, robot.model_data, robot.base, tuple(robot.joints))


@functools.lru_cache(maxsize=8)
def _num_actuators(model, model_data, base, joints) -> int:
    """The number of actuators of a robot (its tracked joints: one each)."""
    from drake_fdi.arm import ARM_JOINT_NAMES
    from drake_fdi.robot import ARM, RobotConfig, robot_plant

    if model == ARM:
        return len(ARM_JOINT_NAMES)
    config = RobotConfig(model=model, model_data=model_data, base=base, joints=list(joints))
    return robot_plant(config).num_velocities()


def run_spec(config, index: int) -> Scenario:
    """The Scenario of run ``index`` of the :class:`~drake_fdi.campaign.CampaignConfig`
    ``config``: the base with this run's draws (reproducible).

    Args:
        config: the campaign, validated.
        index: the run's index, ≥ 0: its draws (nominal or not, fault kind, actuator,
            size, onset, model errors, noise seed) come from
            ``numpy.random.default_rng([config.seed, index])`` alone.
    """
    rng = np.random.default_rng([config.seed, index])
    nominal = rng.random() < config.nominal_share
    kinds = sorted(config.faults)
    kind = str(rng.choice(kinds)) if kinds else None
    actuator = int(rng.choice(actuator_choices(config)))
    lo, hi = config.faults[kind] if kind else (1.0, 1.0)
    magnitude = float(np.exp(rng.uniform(np.log(lo), np.log(hi)))) if lo < hi else float(lo)
    onset = float(rng.uniform(*config.onset))
    mass_error = float(rng.uniform(*config.mass_error))
    friction_error = float(rng.uniform(*config.friction_error))
    seed = int(rng.integers(0, 2**32))
    scenario = replace(
        config.base, seed=seed, faults=[], log_period=RESIDUAL_PERIOD, log_monitor=True
    )
    if not config.base.model.identified:
        scenario.model = replace(
            config.base.model, mass_error=mass_error, friction_error=friction_error
        )
    if not nominal and kind:
        fields = {"actuator": actuator, "start": onset, SIZE_FIELDS[kind]: magnitude}
        if kind == "vibration":
            fields["frequency"] = config.vibration_frequency
        scenario.faults = [make_fault(kind, **fields)]
    return scenario
