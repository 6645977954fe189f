"""A campaign's configuration: :class:`CampaignConfig`, read from YAML and checked.

A config either runs or is refused before anything runs: :func:`load_campaign` and
:func:`loads_campaign` check the fields (:meth:`CampaignConfig.validate`), then what a
run would check (:func:`check_campaign`): the identified model file loads, every run's
drawn Scenario validates, the diagram of run 0 builds, and a run's estimated memory and
wall time stay within :mod:`~drake_fdi.campaign.cost`'s limits. Errors are ValueErrors
naming the file and the field.

This module does not use ``from __future__ import annotations``: pydrake's
``yaml_load_typed`` reads the dataclass's field types at run time.
"""

import hashlib
from dataclasses import dataclass, field, replace
from pathlib import Path

from pydrake.common.yaml import yaml_dump_typed

from drake_fdi._validation import check_choice, check_finite, check_range
from drake_fdi._yaml import loads_typed
from drake_fdi.campaign._yaml import check_types, read_tree
from drake_fdi.campaign.cost import RunCost
from drake_fdi.excitation import ExcitationConfig
from drake_fdi.faults import SIZE_FIELDS, make_fault
from drake_fdi.scenario import Scenario, check_scenario_tree, resolve_paths
from drake_fdi.trajectories import PaperTrajectory, RandomWaypoints, Waypoints

__all__ = [
    "EXAMPLE_CONFIG",
    "CampaignConfig",
    "CommissioningConfig",
    "NominalRun",
    "campaign_identity",
    "check_campaign",
    "load_campaign",
    "loads_campaign",
    "run_cost",
]


#: The kinds of bands a commissioning calibrates (CommissioningConfig.bands).
BANDS = ("constant", "motion")


@dataclass
class NominalRun:
    """A fault-free run of the campaign's base scenario without the monitor, recorded
    for commissioning (what the robot would log on a nominal motion).

    Args:
        seed: its noise seed (the sensors'), a non-negative integer.
        duration: simulated time (s); 0: the base's.
        trajectory: the motion (``!ExcitationConfig`` for identification, ``!Waypoints``,
            ``!PaperTrajectory``); None: the base's.
    """

    seed: int = 0
    duration: float = 0.0
    trajectory: PaperTrajectory | Waypoints | RandomWaypoints | ExcitationConfig | None = None

    def validate(self, name: str) -> None:
        """ValueError naming the first bad field.

        Args:
            name: where the run is in the config, which the errors name before the field
                (e.g. ``"commissioning.identification"``).
        """
        if (
            isinstance(self.seed, bool)
            or not isinstance(self.seed, int)
            or not (0 <= self.seed < 2**32)
        ):
            raise ValueError(f"{name}.seed must be an integer in [0, 2**32), got {self.seed!r}")
        check_range(f"{name}.duration", self.duration, 0.0, 1e5, low_open=False)
        if self.trajectory is not None:
            try:
                self.trajectory.validate()
            except ValueError as e:
                raise ValueError(f"{name}.trajectory: {e}") from None


@dataclass
class CommissioningConfig:
    """How a campaign's monitor is commissioned, once before its runs: as on a robot,
    from nominal runs the robot would log (measured signals when the base has sensing).

    1. With ``identify``, the monitor's model is identified
       (:func:`~drake_fdi.identification.identify_energy_model`) from the
       ``identification`` run, starting from a prior: the plant's inertias × (1 +
       ``prior_mass_error``), its true friction × (1 + ``prior_friction_error``).
       Without, the monitor keeps the base's model (exact, or ``base.model.identified``).
    2. The energy floor is set for ``false_alarm_rate`` per nominal run of the base's
       duration from the ``calibration_runs`` runs (seeds ``calibration.seed`` + 0, 1, …)
       together (:func:`~drake_fdi.calibration.calibrate_threshold_on_runs`: the tail of
       their window maxima), and with ``base.monitor.observe`` the observer's per-joint
       thresholds likewise, the rate shared by the joints
       (:func:`~drake_fdi.calibration.calibrate_observer_thresholds_on_runs`); with
       ``margin``, ``margin`` × the largest fault-free |r_E| of the runs instead. The
       energy isolator's noise floor is the largest mean square increment of the fault
       energy over a horizon of a run (:func:`~drake_fdi.calibration.
       calibrate_isolator_noise`).

    What it computes is saved in ``DIR/commissioning/`` (``model.json``,
    ``commissioning.json``, figures) and reused when the campaign resumes; every run's
    monitor uses it.

    Args:
        identify: identify the model (else only calibrate).
        identification: the nominal run the model is identified from.
        prior_mass_error, prior_friction_error: the prior's errors, in (−1, 1).
        calibration: the nominal run the thresholds are calibrated on (another seed:
            calibrate on data the model was not fitted to).
        calibration_runs: how many such runs (1–100; seeds ``calibration.seed`` + k):
            every band is the largest of the runs' (floor, gains, thresholds). One run's
            largest residual is one draw of it: on the UR5 of ``examples/your_robot`` a
            floor from one run let 47 % of the nominal runs alarm.
        false_alarm_rate: the probability in (0, 0.5] that one nominal run alarms
            (0.01 by default), per monitor; the commissioning prints and saves the rate it
            predicts, with its interval, and says when the runs are too few for it.
        margin: None (default), or the factor (≥ 1) on the largest fault-free residual
            instead of a rate (the rule before drake_fdi 0.4: three runs' largest
            residual × 1.5 let 4 of 40 nominal UR5 runs alarm on a motion of its own).
        balances: the balances the model is identified from (``["energy", "momentum"]``,
            the default, or ``["energy"]``, :func:`~drake_fdi.identification.
            identify_energy_model`): the momentum balance pins the model joint by joint,
            which the observer needs (on the UR5 of ``examples/your_robot``, its
            verdicts went from naming three to six faults for one to isolating them).
        bands: ``"constant"`` (a floor and constant per-joint thresholds) or
            ``"motion"``: bands that follow the motion, fitted on the calibration run —
            the energy floor plus Σ k_i ∫|q̇_i| over the window
            (:func:`~drake_fdi.calibration.calibrate_threshold` with ``grow_with_speed``)
            and the observer's th_i + a_i |q̇_i| + b_i |(Bu)_i|
            (:func:`~drake_fdi.calibration.calibrate_observer_bands`).
    """

    identify: bool = True
    identification: NominalRun = field(default_factory=lambda: NominalRun(seed=101))
    prior_mass_error: float = 0.0
    prior_friction_error: float = 0.0
    calibration: NominalRun = field(default_factory=lambda: NominalRun(seed=300))
    calibration_runs: int = 3
    false_alarm_rate: float = 0.01
    margin: float | None = None
    bands: str = "constant"
    balances: list[str] = field(default_factory=lambda: ["energy", "momentum"])

    def validate(self) -> None:
        check_choice("commissioning.bands", self.bands, BANDS)
        if not isinstance(self.identify, bool):
            raise ValueError(f"commissioning.identify must be true or false, got {self.identify!r}")
        self.identification.validate("commissioning.identification")
        self.calibration.validate("commissioning.calibration")
        if (
            isinstance(self.calibration_runs, bool)
            or not isinstance(self.calibration_runs, int)
            or not 1 <= self.calibration_runs <= 100
        ):
            raise ValueError(
                "commissioning.calibration_runs must be an integer in [1, 100], got "
                f"{self.calibration_runs!r}"
            )
        for name in ("prior_mass_error", "prior_friction_error"):
            value = check_finite(f"commissioning.{name}", getattr(self, name))
            if not -1.0 < value < 1.0:
                raise ValueError(f"commissioning.{name} must be in (-1, 1), got {value!r}")
            setattr(self, name, value)
        if self.margin is not None:
            self.margin = check_range("commissioning.margin", self.margin, 1.0, 1e3, low_open=False)
        self.false_alarm_rate = check_range(
            "commissioning.false_alarm_rate", self.false_alarm_rate, 0.0, 0.5
        )
        if not isinstance(self.balances, list | tuple) or tuple(self.balances) not in (
            ("energy",),
            ("energy", "momentum"),
        ):
            raise ValueError(
                "commissioning.balances must be [energy] or [energy, momentum], got "
                f"{self.balances!r}"
            )


@dataclass
class CampaignConfig:
    """A campaign: a base Scenario and the distributions of its runs' draws.

    Args:
        base: the Scenario every run starts from (sensing, model, monitor, duration...).
            The campaign draws each run's fault, model errors and seed, and logs at its
            own period: ``base.faults``, ``base.seed``, ``base.model.mass_error`` /
            ``friction_error``, ``base.log_period`` and ``base.log_monitor`` keep their
            defaults.
        runs: number of runs, in [1, 1e6].
        nominal_share: share of fault-free runs, in [0, 1] (default: all).
        faults: per fault kind (``resistance``, ``efficiency``, ``vibration``), the
            [min, max] range of its size (drawn log-uniformly; each end a valid size of
            the kind, e.g. an efficiency's fraction is at most 1); needed unless every
            run is nominal.
        actuators: the actuators a fault may hit (drawn uniformly), indices of the
            plant's actuators; empty (the default): every actuator.
        onset: [min, max] of the fault's onset (s), uniform, before ``base.duration``.
        vibration_frequency: the vibrations' frequency (Hz), which the simulator's
            ``max_step_size`` must resolve.
        mass_error, friction_error: [min, max] of the monitor's model errors per run
            (uniform, in (-1, 1)), when the base scenario's monitor has no identified
            model (with one they stay [0, 0]).
        deadline: a detection counts within this time after the onset (s).
        seed: the campaign's seed, a non-negative integer.
        commissioning: how the monitor is commissioned before the runs
            (:class:`CommissioningConfig`: its model identified, its thresholds
            calibrated, on nominal runs); None: the base's monitor as given.
    """

    base: Scenario = field(default_factory=Scenario)
    runs: int = 100
    nominal_share: float = 1.0
    # Empty by default: YAML merges a map into its default, so a default entry would
    # stay in every user's map.
    faults: dict[str, list[float]] = field(default_factory=dict)
    actuators: list[int] = field(default_factory=list)
    onset: list[float] = field(default_factory=lambda: [5.0, 15.0])
    vibration_frequency: float = 2.0
    mass_error: list[float] = field(default_factory=lambda: [0.0, 0.0])
    friction_error: list[float] = field(default_factory=lambda: [0.0, 0.0])
    deadline: float = 1.0
    seed: int = 0
    commissioning: CommissioningConfig | None = None

    def validate(self) -> None:
        """ValueError naming the first bad field (the fields alone; see
        :func:`check_campaign` for what needs the files and the plant)."""
        if (
            isinstance(self.runs, bool)
            or not isinstance(self.runs, int)
            or not (1 <= self.runs <= 10**6)
        ):
            raise ValueError(f"runs must be an integer in [1, 1e6], got {self.runs!r}")
        if (
            isinstance(self.seed, bool)
            or not isinstance(self.seed, int)
            or not (0 <= self.seed < 2**63)
        ):
            raise ValueError(f"seed must be an integer in [0, 2**63), got {self.seed!r}")
        check_range("nominal_share", self.nominal_share, 0.0, 1.0, low_open=False)
        if not isinstance(self.faults, dict):
            raise ValueError(f"faults must be a mapping of kinds, got {self.faults!r}")
        unknown = sorted(set(self.faults) - set(SIZE_FIELDS))
        if unknown or (not self.faults and self.nominal_share < 1):
            raise ValueError(
                f"faults must map some of {sorted(SIZE_FIELDS)} to [min, max] "
                f"sizes, got {self.faults!r}"
            )
        _check_actuators(self)
        _span("onset", self.onset, 0.0, 1e9, low_open=False)
        check_range("vibration_frequency", self.vibration_frequency, 0.0, 1e4)
        for kind, span in self.faults.items():
            _span(f"faults[{kind!r}]", span, 0.0, 1e6)
            for size in span:
                fields = {"actuator": 0, "start": 0.0, SIZE_FIELDS[kind]: size}
                if kind == "vibration":
                    fields["frequency"] = self.vibration_frequency
                try:
                    make_fault(kind, **fields)
                except ValueError as e:
                    raise ValueError(f"faults[{kind!r}]: {e}") from None
        _span("mass_error", self.mass_error, -1.0, 1.0, high_open=True)
        _span("friction_error", self.friction_error, -1.0, 1.0, high_open=True)
        check_range("deadline", self.deadline, 0.0, 1e6)
        self.base.validate()
        if self.commissioning is not None:
            _check_commissioning(self)
        if self.onset[1] >= self.base.duration:
            raise ValueError(
                f"onset must end before the base scenario's duration "
                f"({self.base.duration:g} s), got {self.onset!r}"
            )
        _check_base(self)


def _span(name, span, low, high, *, low_open=True, high_open=False):
    if (
        not isinstance(span, list | tuple)
        or len(span) != 2
        or not all(isinstance(v, int | float) and not isinstance(v, bool) for v in span)
        or not (low < span[0] if low_open else low <= span[0])
        or not span[0] <= span[1]
        or not (span[1] < high if high_open else span[1] <= high)
    ):
        lower = "<" if low_open else "<="
        upper = "<" if high_open else "<="
        raise ValueError(
            f"{name} must be [min, max] with {low:g} {lower} min <= max {upper} {high:g}, "
            f"got {span!r}"
        )


def _check_actuators(config: CampaignConfig) -> None:
    """The fields alone; :func:`check_campaign` checks them against the robot."""
    actuators = config.actuators
    if (
        not isinstance(actuators, list)
        or any(isinstance(a, bool) or not isinstance(a, int) or a < 0 for a in actuators)
        or len(set(actuators)) != len(actuators)
    ):
        raise ValueError(
            "actuators must be a list of distinct actuator indices (integers >= 0; empty: "
            f"every actuator), got {actuators!r}"
        )


def _check_commissioning(config: CampaignConfig) -> None:
    commissioning = config.commissioning
    commissioning.validate()
    if commissioning.identify and config.base.model.identified_data:
        raise ValueError(
            "commissioning.identify: the base has an identified model already "
            f"({config.base.model.identified!r}); set identify: false to calibrate it only"
        )
    for name in ("mass_error", "friction_error"):
        if list(getattr(config, name)) != [0.0, 0.0]:
            raise ValueError(
                f"{name} must be [0, 0] with commissioning (the monitor's model is the "
                f"commissioned one: no error is drawn per run), got {getattr(config, name)!r}"
            )
    for name, run in (
        ("identification", commissioning.identification),
        ("calibration", commissioning.calibration),
    ):
        if (
            run.trajectory is None
            and config.base.trajectory is None
            and not (config.base.robot.is_arm)
        ):
            raise ValueError(f"commissioning.{name}.trajectory: the base has no trajectory")


def _check_base(config: CampaignConfig) -> None:
    """Refuses the base fields the campaign sets per run (they would be dropped)."""
    base = config.base
    if base.faults:
        raise ValueError(
            f"base.faults must be empty: the campaign draws each run's fault (from faults, "
            f"actuators, onset), got {len(base.faults)} fault(s)"
        )
    if base.seed != 0:
        raise ValueError(
            f"base.seed must be 0: each run's seed is drawn from the campaign's seed and its "
            f"index; set seed instead, got base.seed: {base.seed!r}"
        )
    for name in ("mass_error", "friction_error"):
        value = getattr(base.model, name)
        if value != 0:
            raise ValueError(
                f"base.model.{name} must be 0: the campaign draws it per run from {name}; "
                f"give {name}: [{value:g}, {value:g}] instead, got {value!r}"
            )
        if base.model.identified and list(getattr(config, name)) != [0.0, 0.0]:
            raise ValueError(
                f"{name} must be [0, 0] with base.model.identified (the identified model "
                f"is the monitor's; no error is drawn), got {getattr(config, name)!r}"
            )
    if base.log_period != 0.0 or base.log_monitor is not True:
        raise ValueError(
            "base.log_period and base.log_monitor must keep their defaults (0, true): a "
            "campaign logs what its records keep, at 1/64 s"
        )
    if "vibration" in config.faults and config.nominal_share < 1:
        from drake_fdi.experiment import STEPS_PER_VIBRATION_PERIOD

        step = base.simulator_config().max_step_size
        f = config.vibration_frequency
        if f * STEPS_PER_VIBRATION_PERIOD * step > 1:
            raise ValueError(
                f"vibration_frequency {f:g} Hz needs integrator steps <= 1/"
                f"({STEPS_PER_VIBRATION_PERIOD} f) = "
                f"{1e3 / (STEPS_PER_VIBRATION_PERIOD * f):.3g} ms, but "
                f"base.simulator.max_step_size is {1e3 * step:.3g} ms: lower the frequency "
                "or the max_step_size"
            )


def _model_path(config: CampaignConfig) -> Path | None:
    """The identified model file of the base scenario (as a run resolves it), or None."""
    identified = config.base.model.identified
    return Path(identified) if identified else None


def campaign_identity(config: CampaignConfig) -> str:
    """The campaign's identity: a hash of its config minus ``runs`` (more runs extend a
    campaign) and of its identified model file's bytes. Two configs that would draw or
    run anything differently have different identities.

    Args:
        config: the campaign as loaded (:func:`load_campaign`): its robot's and its
            identified model's text are inside it, so its YAML covers them.

    Returns:
        16 hexadecimal digits of the SHA-256 of that YAML (with ``runs`` set to 1).
    """
    # the config carries its robot's and its identified model's text (read when it was
    # loaded): hashing its YAML covers them
    digest = hashlib.sha256(yaml_dump_typed(replace(config, runs=1)).encode())
    return digest.hexdigest()[:16]


def run_cost(config: CampaignConfig, *, logged_values: int) -> RunCost:
    """The estimated cost of one run of ``config`` (see :mod:`~drake_fdi.campaign.cost`).

    Args:
        config: the campaign: a run simulates ``config.base.duration`` and logs at
            :data:`~drake_fdi.campaign.draws.RESIDUAL_PERIOD`.
        logged_values: the values a run's diagram logs per sample (all signals; its
            handles' ``logged_values()``).
    """
    from drake_fdi.campaign.draws import RESIDUAL_PERIOD

    return RunCost(
        duration=float(config.base.duration),
        log_period=RESIDUAL_PERIOD,
        logged_values=logged_values,
    )


def check_campaign(config: CampaignConfig) -> RunCost:
    """Everything a run would check, before any runs (ValueError naming the field):
    the fields, the identified model file (exists and loads), every run's drawn Scenario,
    the diagram of run 0, and the estimated cost of a run. Returns that cost.

    Args:
        config: the campaign as parsed (relative paths resolved, the files they name
            read); it is validated in place (:meth:`CampaignConfig.validate`).
    """
    from drake_fdi.campaign.draws import num_actuators, run_spec
    from drake_fdi.scenario import scenario_diagram

    config.validate()
    path = _model_path(config)
    if path is not None and not path.is_file():
        raise ValueError(
            f"base.model.identified: {str(path)!r} is not a file (a relative path is "
            "read from the campaign file's folder)"
        )
    try:
        n = num_actuators(config.base.robot)
    except ValueError as e:
        raise ValueError(f"base.{e}") from None
    if any(a >= n for a in config.actuators):
        raise ValueError(
            f"actuators must be indices of the robot's actuators (0 to {n - 1}: it has "
            f"{n}), got {config.actuators!r}"
        )
    for i in range(config.runs):
        try:
            run_spec(config, i).validate()
        except ValueError as e:
            raise ValueError(f"run {i}'s draws: {e}") from None
    first = run_spec(config, 0)
    try:
        handles = scenario_diagram(first, check_cost=False)  # checked below, with its own log
    except (ValueError, RuntimeError, OSError) as e:
        where = "base.model.identified" if path is not None else "base"
        message = " ".join(str(e).split())
        raise ValueError(f"{where}: the run's diagram cannot be built: {message}") from None
    cost = run_cost(config, logged_values=handles.logged_values())
    cost.check()
    return cost


def _parse_campaign(text: str, *, base_directory: str = "", source: str = "campaign"):
    """The CampaignConfig of YAML ``text``, its fields checked (not the files: see
    :func:`check_campaign`); ValueError prefixed with ``source``."""
    try:
        if isinstance(text, str) and "\0" in text:
            raise ValueError("not YAML text (it holds NUL bytes); is it a YAML file?")
        tree = read_tree(text)
        if tree is None:
            raise ValueError(
                "it is empty; expected a mapping of fields (drake-fdi campaign --print-config "
                "writes an example)"
            )
        if isinstance(tree, dict) and "base" in tree:
            check_scenario_tree(tree["base"], "campaign", "base")
        check_types(CampaignConfig, tree)
        directory = Path(base_directory) if base_directory else Path.cwd()
        config = loads_typed(
            CampaignConfig,
            text,
            "campaign",
            prepare=lambda c: _resolve_base(c, directory),
        )
    except ValueError as e:
        message = str(e).removeprefix("campaign: ")
        raise ValueError(f"{source}: {message}") from None
    return config


def _resolve_base(config: CampaignConfig, directory) -> None:
    """The base scenario's relative paths resolved, its files read (errors name base.)."""
    try:
        resolve_paths(config.base, directory)
    except ValueError as e:
        raise ValueError(f"base.{e}") from None


def load_campaign(path) -> CampaignConfig:
    """The CampaignConfig of a YAML file, checked whole (see :func:`check_campaign`;
    ValueError naming the file and what is wrong). Relative paths in it are read from
    its folder.

    Args:
        path: the YAML file (str or Path), UTF-8 text; one that cannot be read, is not
            text or not a valid campaign is a ValueError naming it.
    """
    path = Path(path)
    source = f"campaign {str(path)!r}"
    text = read_config_text(path, "campaign")
    config = _parse_campaign(text, base_directory=str(path.resolve().parent), source=source)
    try:
        check_campaign(config)
    except ValueError as e:
        raise ValueError(f"{source}: {e}") from None
    return config


def loads_campaign(text: str, *, base_directory: str = "") -> CampaignConfig:
    """The CampaignConfig of a YAML text, checked whole (see :func:`load_campaign`);
    relative paths in it are read from ``base_directory`` (default: the working folder).

    Args:
        text: the campaign's YAML (as :data:`EXAMPLE_CONFIG`); errors start with
            ``campaign:``.
        base_directory: the folder relative paths in ``text`` are read from; empty: the
            working folder.
    """
    config = _parse_campaign(text, base_directory=base_directory)
    try:
        check_campaign(config)
    except ValueError as e:
        raise ValueError(f"campaign: {e}") from None
    return config


def campaign_yaml(path) -> str:
    """The YAML of the campaign file ``path`` with every field, the defaults filled in
    (``drake-fdi campaign FILE --print-config``): the base's robot, trajectory,
    controller (the robot's defaults where the file gives none), friction, simulator,
    and the commissioning's fields. The paths stay as the file gives them; the files
    they name are not copied in. It loads back to the same runs.

    Args:
        path: the campaign file (str or Path); it is loaded and checked whole
            (:func:`load_campaign`: ValueError naming the file and what is wrong).
    """
    import copy

    from pydrake.common.yaml import yaml_dump_typed

    from drake_fdi.experiment import InverseDynamicsGains, PidGains

    config = copy.deepcopy(load_campaign(path))
    tree = read_tree(read_config_text(Path(path), "campaign"))
    given = tree.get("base") if isinstance(tree, dict) else None
    given = given if isinstance(given, dict) else {}
    base = config.base
    if base.trajectory is None:
        base.trajectory = PaperTrajectory()  # validated: only the arm may leave it out
    if base.controller is None:
        base.controller = PidGains() if base.robot.is_arm else InverseDynamicsGains()
    base.simulator = base.simulator_config()
    robot, model = given.get("robot"), given.get("model")
    if isinstance(robot, dict) and isinstance(robot.get("model"), str):
        base.robot.model = robot["model"]  # as the file names it (relative to it)
    if isinstance(model, dict) and isinstance(model.get("identified"), str):
        base.model.identified = model["identified"]
    base.robot.model_data = ""
    base.model.identified_data = ""
    text = yaml_dump_typed(config)
    # Drake leaves out the tag of a union's first type: name it for the reader
    for name, value in (("trajectory", base.trajectory), ("controller", base.controller)):
        text = text.replace(f"\n  {name}:\n", f"\n  {name}: !{type(value).__name__}\n", 1)
    return (
        f"# {path} with every field, the defaults filled in (drake-fdi campaign "
        f"--print-config {path});\n# run it as drake-fdi campaign THIS.yaml --out DIR "
        "(relative paths are read from its folder)\n" + text
    )


def read_config_text(path: Path, what: str) -> str:
    """The text of a config file; ValueError naming ``what`` and the file if it cannot
    be read or is not text."""
    try:
        data = Path(path).read_bytes()
    except OSError as e:
        raise ValueError(f"cannot read the {what} {str(path)!r}: {e.strerror or e}") from None
    try:
        return data.decode("utf-8")
    except UnicodeDecodeError as e:
        raise ValueError(
            f"{what} {str(path)!r}: not UTF-8 text (byte 0x{data[e.start]:02x} at position "
            f"{e.start}); is it a YAML file?"
        ) from None


#: ``drake-fdi campaign --print-config``: the good-encoder profile of docs/campaigns.md
#: ("Two sensing profiles of the paper's arm"), its monitor commissioned as on a robot.
EXAMPLE_CONFIG = """\
# A drake_fdi campaign (drake-fdi campaign THIS.yaml --out DIR). Every field has a
# default; see drake_fdi.campaign.CampaignConfig and drake_fdi.scenario.Scenario.
runs: 200                 # --runs N overrides
nominal_share: 0.5        # the rest get one fault each
faults:                   # kind: [min, max] magnitude, drawn log-uniformly
  efficiency: [0.05, 0.05]
actuators: []             # the fault's actuator, uniform ([]: every actuator)
onset: [5.0, 15.0]        # the fault's onset (s), uniform
deadline: 1.0             # a detection counts within this time after the onset (s)
seed: 2026
commissioning:            # once, before the runs, saved in DIR/commissioning/
  identification: {seed: 101}   # a nominal run (the base's motion; or give a
                                # trajectory: !ExcitationConfig {duration: 20.0})
  prior_mass_error: 0.05        # the identification starts from inertias 5 % off
  prior_friction_error: 0.2     # and friction 20 % off
  calibration: {seed: 300}      # 3 more nominal runs (seeds 300-302) set the
  calibration_runs: 3           # thresholds for
  false_alarm_rate: 0.01        # 1 % false alarms per nominal run (or margin: 1.5,
                                # 1.5 x their largest fault-free residual)
  balances: [energy, momentum]  # the model from both balances (or [energy])
  bands: constant               # or motion: bands that follow the motion
base:                     # the Scenario every run starts from
  duration: 20.0          # robot: the paper's arm (or robot: {model: my.urdf, ...})
  sensing:                # good encoders: 2^18 ticks/rev, 1e-5 rad noise, 1 kHz
    rate: 1000.0
    ticks_per_revolution: 262144
    position_noise: 1.0e-05
    torque_noise: 0.5     # N m: 0.5 % of the arm's largest control torque (~101 N m)
    controller_cutoff: 100.0
    monitor_cutoff: 10.0  # the aligned low-pass on q, velocity, torque the monitor reads
  monitor:
    isolator: {horizon: 2.0}
    observe: true         # the momentum observer beside the energy residual
"""
