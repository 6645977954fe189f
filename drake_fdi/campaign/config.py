"""A campaign's configuration: :class:`CampaignConfig`, read from YAML and checked.

This module does not use ``from __future__ import annotations``: pydrake's
``yaml_load_typed`` reads the dataclass's field types at run time.
"""

from dataclasses import dataclass, field
from pathlib import Path

from drake_fdi._validation import check_range
from drake_fdi.faults import SIZE_FIELDS
from drake_fdi.scenario import Scenario, _loads_typed, _read_yaml_text

__all__ = ["EXAMPLE_CONFIG", "CampaignConfig", "load_campaign", "loads_campaign"]


@dataclass
class CampaignConfig:
    """A campaign (see the module docstring).

    Args:
        base: the Scenario every run starts from (sensing, model, monitor, duration...).
        runs: number of runs.
        nominal_share: share of fault-free runs, in [0, 1] (default: all).
        faults: per fault kind (``resistance``, ``efficiency``, ``vibration``), the
            [min, max] range of its magnitude (drawn log-uniformly); needed unless every
            run is nominal.
        actuators: the actuators a fault may hit (drawn uniformly).
        onset: [min, max] of the fault's onset (s), uniform.
        vibration_frequency: the vibrations' frequency (Hz).
        mass_error, friction_error: [min, max] of the monitor's model errors per run
            (uniform), when the base scenario's monitor has no identified model.
        deadline: a detection counts within this time after the onset (s).
        seed: the campaign's seed.
    """

    base: Scenario = field(default_factory=Scenario)
    runs: int = 100
    nominal_share: float = 1.0
    # Empty by default: YAML merges a map into its default, so a default entry would
    # stay in every user's map.
    faults: dict[str, list[float]] = field(default_factory=dict)
    actuators: list[int] = field(default_factory=lambda: [0, 1])
    onset: list[float] = field(default_factory=lambda: [5.0, 15.0])
    vibration_frequency: float = 2.0
    mass_error: list[float] = field(default_factory=lambda: [0.0, 0.0])
    friction_error: list[float] = field(default_factory=lambda: [0.0, 0.0])
    deadline: float = 1.0
    seed: int = 0

    def validate(self) -> None:
        """ValueError naming the first bad field."""
        if (
            isinstance(self.runs, bool)
            or not isinstance(self.runs, int)
            or not (1 <= self.runs <= 10**6)
        ):
            raise ValueError(f"runs must be an integer in [1, 1e6], got {self.runs!r}")
        check_range("nominal_share", self.nominal_share, 0.0, 1.0, low_open=False)
        unknown = sorted(set(self.faults) - set(SIZE_FIELDS))
        if unknown or (not self.faults and self.nominal_share < 1):
            raise ValueError(
                f"faults must map some of {sorted(SIZE_FIELDS)} to [min, max] "
                f"magnitudes, got {self.faults!r}"
            )
        for kind, span in self.faults.items():
            _span(f"faults[{kind!r}]", span, 0.0, 1e6)
        if not self.actuators or any(not isinstance(a, int) or a < 0 for a in self.actuators):
            raise ValueError(
                f"actuators must be a non-empty list of actuator indices, got {self.actuators!r}"
            )
        _span("onset", self.onset, -1e-12, 1e9)
        if self.onset[1] >= self.base.duration:
            raise ValueError(
                f"onset must end before the base scenario's duration "
                f"({self.base.duration:g} s), got {self.onset!r}"
            )
        _span("mass_error", self.mass_error, -1.0, 1.0)
        _span("friction_error", self.friction_error, -1.0, 1.0)
        check_range("deadline", self.deadline, 0.0, 1e6)
        check_range("vibration_frequency", self.vibration_frequency, 0.0, 1e4)
        self.base.validate()


def _span(name, span, low, high):
    if (
        not isinstance(span, list | tuple)
        or len(span) != 2
        or not all(isinstance(v, int | float) and not isinstance(v, bool) for v in span)
        or not low < span[0] <= span[1] <= high
    ):
        raise ValueError(
            f"{name} must be [min, max] with {low:g} < min <= max <= {high:g}, got {span!r}"
        )


def load_campaign(path) -> CampaignConfig:
    """The CampaignConfig of a YAML file (ValueError naming what is wrong)."""
    path = Path(path)
    config = loads_campaign(_read_yaml_text(path, "campaign"))
    config.base._base_directory = str(path.resolve().parent)
    return config


def loads_campaign(text: str) -> CampaignConfig:
    """The CampaignConfig of a YAML text (see :func:`load_campaign`)."""
    return _loads_typed(CampaignConfig, text, "campaign")


#: ``drake-fdi campaign --print-config``: the good-encoder profile of the README.
EXAMPLE_CONFIG = """\
# A drake_fdi campaign (drake-fdi campaign THIS.yaml --out DIR). Every field has a
# default; see drake_fdi.campaign.CampaignConfig and drake_fdi.scenario.Scenario.
runs: 200                 # --runs N overrides
nominal_share: 0.5        # the rest get one fault each
faults:                   # kind: [min, max] magnitude, drawn log-uniformly
  efficiency: [0.05, 0.05]
actuators: [0, 1]         # the fault's actuator, uniform
onset: [5.0, 15.0]        # the fault's onset (s), uniform
deadline: 1.0             # a detection counts within this time after the onset (s)
seed: 1
base:                     # the Scenario every run starts from
  duration: 20.0
  sensing:                # good encoders: 2^18 ticks/rev, 1e-5 rad noise, 1 kHz
    rate: 1000.0
    ticks_per_revolution: 262144
    position_noise: 1.0e-05
    torque_noise: 0.5     # N m: 0.5 % of the arm's largest control torque (~101 N m)
    controller_cutoff: 100.0
    monitor_cutoff: 10.0  # the aligned low-pass on q, velocity, torque the monitor reads
  model:                  # the monitor's model: an identified one (drake-fdi identify),
    identified: ""        # or model errors drawn per run from mass_error/friction_error
  monitor:
    floor: 0.5            # J: must cover the sensing noise floor (calibrate it)
    detector: {localization: sampled}   # decisions every 1/128 s: a third cheaper than
                          # the witness, which evaluates the residual at every step
    isolator: {horizon: 2.0}
mass_error: [-0.05, 0.05]     # the monitor's inertias: the plant's x (1 + e), uniform
friction_error: [-0.2, 0.2]   # its friction likewise
"""
