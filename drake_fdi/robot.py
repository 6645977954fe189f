"""The robot of a run: the paper's arm, or a URDF/SDF model, as a MultibodyPlant the
energy method applies to (revolute and prismatic joints, the base welded, one actuator
per tracked joint).

    robot:
      model: ur5_robot.urdf          # "arm", a .urdf/.sdf path (relative to the YAML) or
      base: base_link                # a package:// URL; the link welded to the world
      joints: [shoulder_pan_joint, ...]   # tracked and actuated; the others are welded
      q0: {elbow_joint: 1.4}         # the home pose (by joint name; 0 elsewhere)

Visual and collision geometry is left out (the monitor and the tracking experiment need
inertias only; meshes need not be found), so are ``<safety_controller>`` tags (not
supported by Drake). A URDF ``<mimic>`` coupling cannot be held by a continuous plant: a
simulation refuses to track a mimicking joint (leave it out of ``joints``: it is welded
at its ``q0``), a plant for a log's monitor reads it as measured. A link of negative mass
is refused, naming it. A model without actuators (no URDF ``<transmission>``) gets one
per tracked joint; a simulation needs one on every tracked joint; the transmissions of
the joints left out of ``joints`` are dropped.
This module has no ``from __future__ import annotations``: pydrake's ``yaml_load_typed``
reads :class:`RobotConfig`'s field types at run time.
"""

import re
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from drake_fdi._validation import check_finite

__all__ = ["ARM", "RobotConfig", "add_robot", "check_robot_plant", "robot_plant"]

#: The ``model`` naming the paper's 2-link arm.
ARM = "arm"


@dataclass
class RobotConfig:
    """The robot of a :class:`~drake_fdi.scenario.Scenario` (see the module docstring).

    Args:
        model: ``"arm"`` (the paper's 2-link arm, the default), the path of a URDF or SDF
            file (relative paths are resolved against the YAML file that names them when
            it is loaded), or a ``package://`` URL Drake's package map resolves.
        base: the link welded to the world; empty: the model's root link (unless the
            model welds it to ``world`` itself).
        joints: the joints the run tracks and actuates, by name; empty: every revolute
            and prismatic joint. The others are welded at their ``q0`` position.
        q0: the home pose, by joint name (rad or m; joints not named: 0). The excitation
            trajectory moves around it; welded joints stay there.
        model_data: the model file's text (filled when a YAML is loaded: a scenario
            carries its robot wherever it runs); empty: read ``model``.
    """

    model: str = ARM
    base: str = ""
    joints: list[str] = field(default_factory=list)
    q0: dict[str, float] = field(default_factory=dict)
    model_data: str = ""

    @property
    def is_arm(self) -> bool:
        return self.model == ARM

    def validate(self) -> None:
        """ValueError naming the first bad field (without parsing the model)."""
        if not isinstance(self.model, str) or not self.model:
            raise ValueError(
                "robot.model must be 'arm', a URDF/SDF file or a package:// URL, "
                f"got {self.model!r}"
            )
        if not self.is_arm and not self.model.startswith("package://"):
            suffix = Path(self.model).suffix.lower()
            if suffix not in (".urdf", ".sdf", ".xml"):
                raise ValueError(
                    f"robot.model must be 'arm', a .urdf or .sdf file or a package:// URL, "
                    f"got {self.model!r}"
                )
        if not isinstance(self.joints, list) or not all(isinstance(j, str) for j in self.joints):
            raise ValueError(f"robot.joints must be a list of joint names, got {self.joints!r}")
        if len(set(self.joints)) != len(self.joints):
            raise ValueError(f"robot.joints names a joint twice: {self.joints!r}")
        if not isinstance(self.q0, dict):
            raise ValueError(f"robot.q0 must map joint names to positions, got {self.q0!r}")
        for name, value in self.q0.items():
            check_finite(f"robot.q0[{name!r}]", value)
        if self.is_arm and (self.base or self.joints):
            raise ValueError("robot: the paper's arm takes no base or joints")

    def resolved(self, directory) -> "RobotConfig":
        """A copy whose relative model path is resolved against ``directory``, with the
        model file's text read into ``model_data`` (nothing to do for the arm, a
        ``package://`` URL, or a config that carries its text already).

        Args:
            directory: the folder a relative ``model`` path is read from (the YAML
                file's).

        Raises:
            ValueError: a bad field, or a model file that cannot be read.
        """
        from dataclasses import replace

        self.validate()
        if self.model.startswith("package://") and not self.model_data:
            _package_path(self.model)  # refused when loaded, naming the URL
        if self.is_arm or self.model.startswith("package://") or self.model_data:
            return self
        path = Path(self.model)
        if not path.is_absolute():
            path = (Path(directory) / path).resolve()
        try:
            data = path.read_text(encoding="utf-8")
        except (OSError, UnicodeDecodeError) as e:
            reason = getattr(e, "strerror", None) or "not UTF-8 text"
            raise ValueError(
                f"robot.model: cannot read {str(path)!r}: {reason} (a relative path is read "
                "from the YAML file's folder)"
            ) from None
        return replace(self, model=str(path), model_data=data)


def _package_path(model: str) -> Path:
    """The file a ``package://`` URL names; ValueError naming ``robot.model`` if the
    package is unknown or the file is not there."""
    from pydrake.multibody.parsing import PackageMap

    try:
        path = Path(PackageMap().ResolveUrl(model))
    except RuntimeError as e:
        reason = str(e).splitlines()[0].removeprefix("error: ")
        found = re.search(r"resolved to '(.*)' which does not exist", reason)
        if found:
            reason = f"resolves to {found.group(1)!r}, which does not exist"
        raise ValueError(f"robot.model {model!r}: {reason}") from None
    if not path.is_file():
        raise ValueError(f"robot.model {model!r}: resolves to {str(path)!r}, which is not a file")
    return path


def _model_text(model: str, data: str = "") -> tuple[str, str]:
    """(text, "urdf" | "sdf") of a model file or package:// URL (or of its text
    ``data``)."""
    if data:
        kind = "sdf" if model.lower().endswith(".sdf") or "<sdf" in data[:2000] else "urdf"
        return data, kind
    path = _package_path(model) if model.startswith("package://") else Path(model)
    try:
        text = path.read_text(encoding="utf-8")
    except OSError as e:
        raise ValueError(f"robot.model: cannot read {str(path)!r}: {e.strerror or e}") from None
    except UnicodeDecodeError:
        raise ValueError(f"robot.model: {str(path)!r} is not a text URDF/SDF file") from None
    kind = "sdf" if path.suffix.lower() == ".sdf" or "<sdf" in text[:2000] else "urdf"
    return text, kind


def _strip(text: str) -> str:
    """The model's text without geometry, mimic couplings and safety controllers (the
    couplings are read first: :func:`_inspect`)."""
    text = re.sub(r"<(visual|collision)\b.*?</\1>", "", text, flags=re.S)
    text = re.sub(r"<(visual|collision)\b[^>]*/>", "", text)
    text = re.sub(r"<safety_controller\b[^>]*/>", "", text)
    return re.sub(r"<mimic\b[^>]*/>", "", text)


def _inspect(text: str, kind: str, model: str) -> dict[str, str]:
    """{joint: the joint it mimics} of a model's text (URDF ``<mimic>``); ValueError
    naming the link of a negative or non-finite mass (Drake would only warn and go on
    with another inertia). Text that is not XML is left to Drake's parser."""
    import math
    import xml.etree.ElementTree as ET

    try:
        root = ET.fromstring(text)
    except ET.ParseError:
        return {}
    for link in root.iter("link"):
        mass = link.find("inertial/mass")
        if mass is None:
            continue
        value = mass.get("value") if kind == "urdf" else mass.text
        try:
            m = float(value)
        except (TypeError, ValueError):
            m = math.nan
        if not (math.isfinite(m) and m >= 0):
            raise ValueError(
                f"robot.model {model!r}: link {link.get('name')!r} has mass {value}; a "
                "link's mass must be a finite number >= 0 (kg)"
            )
    mimics = {}
    for joint in root.iter("joint"):
        mimic = joint.find("mimic")
        if mimic is not None and joint.get("name"):
            mimics[joint.get("name")] = mimic.get("joint") or mimic.text or "?"
    return mimics


def _drop_transmissions(text: str, keep) -> str:
    """The URDF ``text`` without the ``<transmission>``s of joints not in ``keep``: a
    joint left out of ``robot.joints`` gets no actuator (Drake cannot remove one without
    leaving a hole in the actuators' numbering)."""

    def drop(match):
        joints = re.findall(r"<joint\s[^>]*name\s*=\s*[\"']([^\"']+)", match.group(0))
        return match.group(0) if not joints or set(joints) & set(keep) else ""

    return re.sub(r"<transmission\b.*?</transmission>", drop, text, flags=re.S)


def _add_model(plant, config: RobotConfig, *, simulated: bool = False):
    """Parses the model into ``plant`` (not finalized): welds the base and the joints not
    tracked, gives every tracked joint an actuator; with ``simulated``, a tracked joint
    that mimics another (URDF ``<mimic>``) is refused (a continuous plant cannot hold
    the coupling: the joint would move on its own)."""
    from pydrake.common.eigen_geometry import AngleAxis
    from pydrake.math import RigidTransform, RotationMatrix
    from pydrake.multibody.parsing import Parser

    text, kind = _model_text(config.model, config.model_data)
    mimics = _inspect(text, kind, config.model)
    text = _strip(text)
    if config.joints and kind == "urdf":
        text = _drop_transmissions(text, config.joints)
    try:
        instances = Parser(plant).AddModelsFromString(text, kind)
    except RuntimeError as e:
        raise ValueError(
            f"robot.model: cannot parse {config.model!r}: {str(e).splitlines()[0]}"
        ) from None
    joints = {plant.get_joint(j).name(): plant.get_joint(j) for j in plant.GetJointIndices()}
    children = {j.child_body().name() for j in joints.values()}
    roots = [
        plant.get_body(b).name()
        for instance in instances
        for b in plant.GetBodyIndices(instance)
        if plant.get_body(b).name() not in children
    ]
    base = config.base or (roots[0] if roots else "")
    if base and base not in children:
        if not plant.HasBodyNamed(base):
            raise ValueError(f"robot.base: no link {base!r} in {config.model!r}; roots: {roots}")
        plant.WeldFrames(plant.world_frame(), plant.GetBodyByName(base).body_frame())
    movable = {n: j for n, j in joints.items() if j.num_velocities() == 1}
    unknown = sorted(set(config.joints) - set(movable))
    if unknown:
        raise ValueError(
            f"robot.joints: no revolute or prismatic joint {unknown} in {config.model!r}; "
            f"joints: {sorted(movable)}"
        )
    unknown = sorted(set(config.q0) - set(movable))
    if unknown:
        raise ValueError(f"robot.q0: no joint {unknown}; joints: {sorted(movable)}")
    tracked = set(config.joints or movable)
    coupled = sorted(name for name in tracked if name in mimics)
    if simulated and coupled:
        name = coupled[0]
        raise ValueError(
            f"robot.joints: joint {name!r} of {config.model!r} mimics {mimics[name]!r} (a "
            "URDF <mimic>), a coupling a continuous plant cannot hold: it would move and be "
            "actuated on its own; leave it out of robot.joints (it is then welded at its q0)"
        )
    for name, joint in movable.items():
        if name in tracked:
            continue
        q = float(config.q0.get(name, 0.0))
        if joint.type_name() == "revolute":
            pose = RigidTransform(RotationMatrix(AngleAxis(q, joint.revolute_axis())))
        else:
            pose = RigidTransform(np.asarray(joint.translation_axis()) * q)
        parent, child = joint.frame_on_parent(), joint.frame_on_child()
        for index in plant.GetJointActuatorIndices():
            if plant.get_joint_actuator(index).joint().index() == joint.index():
                raise ValueError(
                    f"robot.joints: {config.model!r} gives joint {name!r} an actuator, and "
                    "only a URDF's <transmission>s can be left out; track the joint "
                    "(robot.joints) or remove its actuator from the model"
                )
        plant.RemoveJoint(joint)
        plant.WeldFrames(parent, child, pose)
    if not plant.num_actuators():  # a model without transmissions: one per tracked joint
        for name in sorted(tracked, key=lambda n: movable[n].index()):
            plant.AddJointActuator(f"{name}_actuator", movable[name])


def check_robot_plant(plant, *, who: str = "robot", actuated: bool = True) -> None:
    """ValueError unless the energy method applies to ``plant``: revolute, prismatic and
    weld joints only (no floating base) and, with ``actuated``, one actuator per velocity
    (what tracking needs).

    Args:
        plant: a finalized MultibodyPlant.
        who: what the error message names (e.g. the option that gave the robot).
        actuated: require one actuator per velocity too.
    """
    for index in plant.GetJointIndices():
        joint = plant.get_joint(index)
        kind = joint.type_name()
        if kind not in ("revolute", "prismatic", "weld"):
            what = "a floating base" if joint.num_velocities() == 6 else f"a {kind} joint"
            raise ValueError(
                f"{who}: joint {joint.name()!r} is {what}; the energy balance here covers "
                "revolute, prismatic and weld joints: weld the base (robot.base) or leave "
                "the joint out (robot.joints)"
            )
    n, nu = plant.num_velocities(), plant.num_actuators()
    if actuated and (plant.num_positions() != n or nu != n):
        raise ValueError(
            f"{who}: the plant must have one actuator per tracked joint; got nq = "
            f"{plant.num_positions()}, nv = {n}, nu = {nu}"
        )


def add_robot(builder, config: RobotConfig, *, scene_graph: bool = True, time_step: float = 0.0):
    """Adds the robot of ``config`` to ``builder``; returns the finalized plant.

    Args:
        builder: a DiagramBuilder.
        config: the :class:`RobotConfig`.
        scene_graph: add a SceneGraph too (for visualization), connected to the plant.
        time_step: the plant's time step (s); 0, the default, for a continuous plant
            (what the energy balance needs).

    Raises:
        ValueError: a bad config, or a robot the method does not apply to (see
            :func:`check_robot_plant`).
    """
    from pydrake.multibody.plant import AddMultibodyPlantSceneGraph, MultibodyPlant

    from drake_fdi.arm import add_two_link_arm

    config.validate()
    if config.is_arm:
        return add_two_link_arm(builder, time_step=time_step, scene_graph=scene_graph)
    if scene_graph:
        plant, _ = AddMultibodyPlantSceneGraph(builder, time_step)
    else:
        plant = builder.AddSystem(MultibodyPlant(time_step))
    _add_model(plant, config, simulated=True)
    plant.Finalize()
    check_robot_plant(plant)
    return plant


def robot_plant(config: RobotConfig):
    """A standalone finalized continuous plant of ``config`` (for a monitor or a log:
    joints without an actuator are allowed, e.g. a passive finger).

    Args:
        config: the :class:`RobotConfig` (``RobotConfig()``: the paper's arm).

    Raises:
        ValueError: a bad config, or a robot the method does not apply to.
    """
    from pydrake.multibody.plant import MultibodyPlant

    config.validate()
    plant = MultibodyPlant(0.0)
    if config.is_arm:
        from pydrake.multibody.parsing import Parser

        from drake_fdi.arm import models_dir, two_link_arm_urdf

        parser = Parser(plant)
        parser.package_map().Add("drake_fdi", str(models_dir()))
        parser.AddModels(str(two_link_arm_urdf()))
        plant.Finalize()
        return plant
    _add_model(plant, config)
    plant.Finalize()
    check_robot_plant(plant, actuated=False)
    return plant


def home_positions(plant, config: RobotConfig) -> np.ndarray:
    """q0 of ``config`` in the plant's position order (0 where not given)."""
    q = np.zeros(plant.num_positions())
    for name, value in config.q0.items():
        if plant.HasJointNamed(name):
            q[plant.GetJointByName(name).position_start()] = float(value)
    return q
