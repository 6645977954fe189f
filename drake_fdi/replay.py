"""See the fault: a Meshcat replay of a run, as one standalone HTML file.

:func:`write_replay` replays a logged run (a :class:`~drake_fdi.results.SimulationResult`
from a simulation or from :func:`~drake_fdi.offline.analyze_log`) through Drake's
``MeshcatVisualizer``: the logged joint positions are published frame by frame into a
Meshcat recording, and ``Meshcat.StaticHtml()`` writes the scene, the animation and the
viewer into one file that opens in any browser without a server.

What the replay shows, and how the two views stay apart:

- **ground truth** (what was injected): from each fault's onset, the faulty joint's
  child link is drawn over in translucent **red** (a copy of its visual geometry, 4 %
  larger), until the fault ends;
- **the monitor's view** (what it concluded): from the detection instant, a **yellow
  disc** around each joint the diagnosis blames (the joints of its isolated patterns;
  none for an *unknown* fault);
- a caption (HTML over the scene: Meshcat has no text in its scene) with the faults,
  the detection instant, the isolated patterns and magnitudes, and this legend.

Meshcat serves its viewer on a local port while the replay is recorded: the server
binds to localhost only and is closed when :func:`write_replay` returns. A busy port
or a machine without networking raises a one-line RuntimeError.
"""

from __future__ import annotations

import gc
import html
import logging
import math
import os
import secrets
from pathlib import Path

import numpy as np

__all__ = ["REPLAY_FPS", "write_replay"]

#: Frames per second of the recording.
REPLAY_FPS = 32.0

_FAULT_RGBA = (0.9, 0.05, 0.05, 0.55)
_BLAME_RGBA = (1.0, 0.85, 0.0, 0.9)


def _open_meshcat(port: int | None):
    from pydrake.geometry import Meshcat, MeshcatParams

    params = MeshcatParams()
    params.host = "localhost"
    if port is not None:
        params.port = int(port)
    try:
        return Meshcat(params)
    except RuntimeError as e:
        where = f"port {port}" if port is not None else "a free port in 7000-7099"
        raise RuntimeError(
            f"replay: Meshcat could not open {where} on localhost ({' '.join(str(e).split())})"
        ) from None


def _scene_graph(builder):
    for system in builder.GetSystems():
        if system.get_name() == "scene_graph":
            return system
    raise ValueError(
        "plant_builder must add the plant with a SceneGraph "
        "(AddMultibodyPlantSceneGraph) so that it has visual geometry"
    )


def _body_path(plant, body) -> str:
    return f"/drake/visualizer/{plant.GetModelInstanceName(body.model_instance())}/{body.name()}"


def _joint_of_actuator(plant, actuator: int):
    from pydrake.multibody.tree import JointActuatorIndex

    return plant.get_joint_actuator(JointActuatorIndex(int(actuator))).joint()


def _overlay_link(meshcat, plant, scene_graph_context_inspector, joint, path_name):
    """A red copy of the visual geometry of ``joint``'s child link, under its path."""
    from pydrake.geometry import Rgba, Role

    inspector = scene_graph_context_inspector
    body = joint.child_body()
    frame = plant.GetBodyFrameIdIfExists(body.index())
    base = f"{_body_path(plant, body)}/{path_name}"
    count = 0
    if frame is not None:
        for gid in inspector.GetGeometries(frame, Role.kIllustration):
            path = f"{base}/{count}"
            meshcat.SetObject(path, inspector.GetShape(gid), Rgba(*_FAULT_RGBA))
            pose = inspector.GetPoseInFrame(gid).GetAsMatrix4()
            pose[:3, :3] *= 1.04
            meshcat.SetTransform(path, pose)
            count += 1
    if count == 0:  # no visual geometry on the link: a sphere at the joint
        from pydrake.geometry import Sphere

        meshcat.SetObject(f"{base}/0", Sphere(0.08), Rgba(*_FAULT_RGBA))
    return base


def _ring_at_joint(meshcat, plant, joint, path_name, radius):
    """A flat ring (a short cylinder) around ``joint``'s axis, fixed to its child link."""
    from pydrake.geometry import Cylinder, Rgba
    from pydrake.math import RigidTransform, RotationMatrix

    body = joint.child_body()
    path = f"{_body_path(plant, body)}/{path_name}"
    axis = None
    for getter in ("revolute_axis", "translation_axis"):
        if hasattr(joint, getter):
            axis = np.asarray(getattr(joint, getter)(), dtype=float)
    x_cj = joint.frame_on_child().GetFixedPoseInBodyFrame()
    axis_c = x_cj.rotation().multiply(axis if axis is not None else np.array([0.0, 0.0, 1.0]))
    rotation = RotationMatrix.MakeFromOneVector(axis_c, 2)
    meshcat.SetObject(path, Cylinder(radius, 0.02 * radius / 0.15), Rgba(*_BLAME_RGBA))
    meshcat.SetTransform(path, RigidTransform(rotation, x_cj.translation()))
    return path


def _blamed_actuators(diagnosis, plant) -> list[int]:
    """Actuators of the isolated patterns (labels ``"{joint name}-f{j}"``)."""
    from drake_fdi._plant import actuator_joint_names

    names = actuator_joint_names(plant)
    blamed = []
    for label in diagnosis.isolated_faults:
        name = label.rpartition("-f")[0]
        if name in names and names.index(name) not in blamed:
            blamed.append(names.index(name))
    return blamed


def _caption(result, diagnosis) -> str:
    faults = result.metadata.get("faults", [])
    lines = ["<b>drake_fdi replay</b>"]
    if faults:
        for f in faults:
            end = f.get("end")
            until = f" until {end:g} s" if end is not None else ""
            lines.append(
                f"fault (<span style='color:#e00'>red link</span>): {f['label']} "
                f"from {f['start']:g} s{until}"
            )
    elif result.metadata.get("source") == "analyze_log":
        lines.append("ground truth: not known (a recorded log, analysed offline)")
    else:
        lines.append("no fault injected")
    verdict = diagnosis.summary() if diagnosis is not None else "no monitor"
    lines.append(
        f"monitor (<span style='color:#c90'>yellow disc</span> from the detection): "
        f"{html.escape(verdict)}"
    )
    style = (
        "position:fixed;left:8px;bottom:8px;z-index:10;max-width:70%;padding:6px 9px;"
        "background:rgba(255,255,255,0.85);font:13px sans-serif;border-radius:4px"
    )
    return f'<div id="drake_fdi_caption" style="{style}">' + "<br>".join(lines) + "</div>"


def write_replay(
    result,
    path,
    *,
    plant_builder=None,
    camera=None,
    port: int | None = None,
    fps: float = REPLAY_FPS,
    quiet: bool = False,
) -> Path:
    """Writes the Meshcat replay of ``result`` to ``path`` (an .html file); returns it.

    Args:
        result: a SimulationResult with ``q`` logged, finite at every sample (faults and
            diagnosis from its metadata).
        path: the HTML file to write (written whole: to a temporary name, then renamed;
            on a failure the temporary file is removed).
        plant_builder: ``plant_builder(builder)`` adds the same plant with a SceneGraph
            (AddMultibodyPlantSceneGraph) to ``builder`` and returns it, finalized;
            default the paper's arm (:func:`~drake_fdi.arm.add_two_link_arm`).
        camera: (camera position, target) in world coordinates, or None for a view of
            the paper arm's plane of motion from the front.
        port: Meshcat's local port (None: the first free one in 7000–7099).
        fps: frames per second of the replay.
        quiet: silence Drake's INFO line about the Meshcat server it starts (and stops
            before returning).

    Raises:
        ValueError: a bad argument, naming it — among them ``path`` a folder or in a
            missing one, ``result`` without ``q`` or with NaN/inf in it — before any
            server starts or any file is written.
        RuntimeError: Meshcat could not open its port.
    """
    from drake_fdi._validation import as_finite_vector, check_range

    fps = check_range("fps", fps, 0.0, 240.0)
    if plant_builder is not None and not callable(plant_builder):
        raise ValueError(
            f"plant_builder must be a function of a DiagramBuilder, got {plant_builder!r}"
        )
    if port is not None and (
        isinstance(port, bool)
        or not isinstance(port, (int, np.integer))
        or not 1024 <= port <= 65535
    ):
        raise ValueError(f"port must be an integer in 1024-65535 or None, got {port!r}")
    if camera is not None:
        if len(camera) != 2:
            raise ValueError(f"camera must be (position, target), got {camera!r}")
        camera = tuple(as_finite_vector(f"camera[{i}]", c, 3) for i, c in enumerate(camera))
    path = Path(path)
    if path.is_dir():
        raise ValueError(f"path {str(path)!r} is a folder: give the .html file to write")
    if not path.parent.is_dir():
        raise ValueError(f"path: the folder {str(path.parent)!r} does not exist")
    if "q" not in result:
        raise ValueError("result must hold the logged joint positions 'q'")
    q = np.asarray(result["q"], dtype=float)
    if q.ndim != 2 or len(q) != len(result.time):
        raise ValueError(f"result's q must be (samples, positions), got shape {q.shape}")
    bad = np.flatnonzero(~np.all(np.isfinite(q), axis=1))
    if len(bad):
        k = int(bad[0])
        raise ValueError(
            f"result's q must be finite: sample {k} (t = {float(result.time[k]):.9g} s) is "
            f"{q[k]} ({len(bad)} such samples); a replay draws the robot at every frame"
        )
    for i, fault in enumerate(result.metadata.get("faults", [])):
        if not math.isfinite(fault.get("start", math.nan)):
            raise ValueError(f"result's faults[{i}] has no finite start: {fault!r}")
    drake_log = logging.getLogger("drake")
    level = drake_log.level
    if quiet:
        drake_log.setLevel(logging.WARNING)
    try:
        page = _record(result, q, plant_builder, camera, port, fps)
    finally:
        drake_log.setLevel(level)
    gc.collect()  # the recording's last references (a cycle): the server closes here
    caption = _caption(result, result.diagnosis)
    page = (
        page.replace("</body>", caption + "\n</body>", 1) if "</body>" in page else page + caption
    )
    temporary = path.with_name(f".{path.name}.{secrets.token_hex(4)}.tmp")
    fd = os.open(temporary, os.O_WRONLY | os.O_CREAT | os.O_EXCL, 0o666)  # umask applies
    try:
        with os.fdopen(fd, "w", encoding="utf-8") as f:
            f.write(page)
        os.replace(temporary, path)
    except BaseException:
        Path(temporary).unlink(missing_ok=True)  # a full disk leaves no partial file
        raise
    return path


def _record(result, q, plant_builder, camera, port, fps) -> str:
    """The StaticHtml of the replay (the Meshcat server lives inside this call)."""
    from pydrake.geometry import MeshcatVisualizer, MeshcatVisualizerParams
    from pydrake.multibody.plant import MultibodyPlant
    from pydrake.systems.framework import DiagramBuilder

    from drake_fdi.arm import add_two_link_arm

    builder = DiagramBuilder()
    plant = (plant_builder or add_two_link_arm)(builder)
    if not isinstance(plant, MultibodyPlant) or not plant.is_finalized():
        raise ValueError(
            f"plant_builder must return the finalized MultibodyPlant it added, got {plant!r}"
        )
    scene_graph = _scene_graph(builder)
    if q.shape[1] != plant.num_positions():
        raise ValueError(
            f"result's q has {q.shape[1]} columns, the plant has {plant.num_positions()} positions"
        )
    meshcat = _open_meshcat(port)
    visualizer = MeshcatVisualizer.AddToBuilder(
        builder, scene_graph, meshcat, MeshcatVisualizerParams()
    )
    diagram = builder.Build()
    context = diagram.CreateDefaultContext()
    plant_context = plant.GetMyMutableContextFromRoot(context)
    visualizer_context = visualizer.GetMyContextFromRoot(context)
    visualizer.ForcedPublish(visualizer_context)  # the scene, before the markers
    recording = visualizer.StartRecording(set_transforms_while_recording=False)
    t = np.asarray(result.time, dtype=float)
    frames = np.arange(t[0], t[-1] + 1e-9, 1.0 / fps)
    finite = np.all(np.isfinite(q), axis=1)
    for time in frames:
        k = min(int(np.searchsorted(t, time)), len(t) - 1)
        if not finite[k]:
            continue
        context.SetTime(time)
        plant.SetPositions(plant_context, q[k])
        visualizer.ForcedPublish(visualizer_context)
    visualizer.StopRecording()
    inspector = scene_graph.model_inspector()
    end_frame = recording.frame(float(frames[-1]))
    for i, fault in enumerate(result.metadata.get("faults", [])):
        joint = _joint_of_actuator(plant, fault["actuator"])
        marker = _overlay_link(meshcat, plant, inspector, joint, f"drake_fdi_fault_{i}")
        _animate_visibility(recording, marker, fault["start"], fault.get("end"), end_frame)
    diagnosis = result.diagnosis
    if diagnosis is not None and diagnosis.detected:
        radius = 0.15
        for a in _blamed_actuators(diagnosis, plant):
            ring = _ring_at_joint(
                meshcat, plant, _joint_of_actuator(plant, a), f"drake_fdi_blamed_{a}", radius
            )
            _animate_visibility(recording, ring, diagnosis.detection_time, None, end_frame)
    visualizer.PublishRecording()
    position, target = camera or ((0.9, -3.0, 0.6), (0.0, 0.0, 0.0))
    meshcat.SetCameraPose(np.asarray(position, float), np.asarray(target, float))
    return meshcat.StaticHtml()


def _animate_visibility(recording, path, start, end, end_frame):
    """``path`` hidden before ``start`` (s), shown on [start, end), in the recording."""
    first = recording.frame(float(start))
    recording.SetProperty(0, path, "visible", False)
    if first > 0:
        recording.SetProperty(first - 1, path, "visible", False)
    recording.SetProperty(max(first, 0), path, "visible", True)
    if end is not None and math.isfinite(end):
        last = recording.frame(float(end))
        recording.SetProperty(last, path, "visible", False)
    elif end_frame > first:
        recording.SetProperty(end_frame, path, "visible", True)
