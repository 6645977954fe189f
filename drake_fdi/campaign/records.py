"""A campaign run's record, :class:`RunRecord`: written by the worker, stored as
``runs/run-NNNNN.json``, read by the metrics. Pure Python (no Drake).

The JSON is one object, :data:`SCHEMA` in ``"schema"``, the fields of :class:`RunRecord`
by name (a nominal run's ``fault`` is null, each diagnosis is
:meth:`~drake_fdi.diagnosis.Diagnosis.to_dict`, a sample that is not a number is null).
:meth:`RunRecord.from_json` is the only reader: it checks every field and raises a
ValueError naming the first one that is wrong. The records of drake_fdi 0.2.0 (a dict
without ``"schema"``: the fault's size in ``magnitude``, the observer's margin in
``observer_residual``, no campaign identity) are converted; a newer schema is refused,
saying so.
"""

from __future__ import annotations

import json
import math
from dataclasses import dataclass, field, fields

from drake_fdi.diagnosis import Diagnosis

__all__ = ["SCHEMA", "FaultRecord", "RunRecord"]

#: The version of the record format this module writes (0: drake_fdi 0.2.0's dicts).
SCHEMA = 1

_STATUSES = ("ok", "failed")


@dataclass(frozen=True)
class FaultRecord:
    """The fault a campaign run injected.

    Args:
        kind: ``resistance``, ``efficiency`` or ``vibration``
            (:data:`~drake_fdi.faults.FAULT_KINDS`).
        actuator: the 0-based index of the actuator it hit.
        start: its onset (s).
        size: its size K (the kind's :data:`~drake_fdi.faults.SIZE_FIELDS` field).
        label: its pattern label, e.g. ``"J2-f2"``.
    """

    kind: str
    actuator: int
    start: float
    size: float
    label: str


@dataclass(frozen=True)
class RunRecord:
    """What one campaign run left (plain data; see the module docstring).

    Args:
        index: the run's index in its campaign.
        status: ``"ok"``, or ``"failed"`` (then ``error`` says why).
        campaign: the identity of the campaign it belongs to (a hash of its config minus
            ``runs``, :func:`~drake_fdi.campaign.config.campaign_identity`); empty for a
            record of drake_fdi 0.2.0, which did not store it.
        duration: the simulated time (s).
        seed: the run's noise seed.
        fault: the injected fault, or None for a nominal run.
        diagnosis: the energy monitor's verdict.
        observer_diagnosis: the momentum observer's verdict, or None without it.
        residual_time: the sample times (s) of the series below.
        residual: the energy residual r_E (J), sampled for the ROC.
        threshold: the energy monitor's threshold (J) at the same samples.
        observer_margin: max_i |r_i| / th_i of the observer's residual r over its per-joint
            thresholds th (1 = at a threshold; NaN where the observer paused on invalid
            data), or None without the observer.
        simulation_time: wall time (s) in the simulator.
        wall_time: wall time (s) of the whole run in its worker.
        error: ``"Type: message"`` of a failed run.
        traceback: the last frames of a failed run's traceback.
        scenario: the run's Scenario as YAML (what reproduces it).
        commissioning: {file name: digest} of the ``commissioning/`` files the run's
            monitor was commissioned with
            (:func:`~drake_fdi.campaign.commission.commissioning_digests`); None for a
            campaign without commissioning (or a record written before it was stored).
    """

    index: int
    status: str
    campaign: str = ""
    duration: float | None = None
    seed: int | None = None
    fault: FaultRecord | None = None
    diagnosis: Diagnosis | None = None
    observer_diagnosis: Diagnosis | None = None
    residual_time: tuple[float, ...] = ()
    residual: tuple[float, ...] = ()
    threshold: tuple[float, ...] = ()
    observer_margin: tuple[float, ...] | None = None
    simulation_time: float | None = None
    wall_time: float = 0.0
    error: str | None = None
    traceback: str | None = None
    scenario: str | None = field(default=None, repr=False)
    commissioning: dict[str, str] | None = None

    @property
    def ok(self) -> bool:
        """The run completed (its diagnosis and series are there)."""
        return self.status == "ok"

    def to_dict(self) -> dict:
        """Plain data (JSON-ready; non-finite samples as None)."""
        out = {"schema": SCHEMA}
        for f in fields(self):
            value = getattr(self, f.name)
            if isinstance(value, Diagnosis):
                value = value.to_dict()
            elif isinstance(value, FaultRecord):
                value = {g.name: getattr(value, g.name) for g in fields(value)}
            elif f.name in _SERIES and value is not None:
                value = [x if math.isfinite(x) else None for x in value]
            out[f.name] = value
        return out

    def to_json(self) -> str:
        """The record's JSON text (standard JSON: no NaN)."""
        return json.dumps(self.to_dict(), allow_nan=False, separators=(",", ":"))

    @classmethod
    def from_dict(cls, data, *, source: str = "record") -> RunRecord:
        """The record of plain data (:meth:`to_dict`'s, or drake_fdi 0.2.0's dict).

        Args:
            data: a dict with ``"schema"`` :data:`SCHEMA` and the fields by name, or one
                without ``"schema"`` (drake_fdi 0.2.0's, converted); another schema is
                refused (saying whether it is newer).
            source: what the errors start with (the record's file name).

        Raises:
            ValueError: naming ``source`` and the first field that is missing or wrong.
        """
        if not isinstance(data, dict):
            raise ValueError(f"{source}: a run record is a JSON object, got {_kind(data)}")
        schema = data.get("schema", 0)
        if schema == 0 and "schema" not in data:
            data = _from_legacy(data, source)
        elif schema != SCHEMA or isinstance(schema, bool):
            newer = isinstance(schema, int) and not isinstance(schema, bool) and schema > SCHEMA
            raise ValueError(
                f"{source}: record schema {schema!r} "
                + (
                    f"is newer than this drake_fdi reads ({SCHEMA}): upgrade drake_fdi"
                    if newer
                    else f"is not one this drake_fdi reads ({SCHEMA})"
                )
            )
        known = {f.name for f in fields(cls)}
        unknown = sorted(set(data) - known - {"schema"})
        if unknown:
            raise ValueError(f"{source}: unknown field(s) {unknown} in a run record")
        return cls(**_checked(data, source))

    @classmethod
    def from_json(cls, text, *, source: str = "record") -> RunRecord:
        """The record of its JSON text (see :meth:`from_dict`).

        Args:
            text: the JSON, as str or bytes (a file's content as read).
            source: what the errors start with, as for :meth:`from_dict`.
        """
        try:
            data = json.loads(text)
        except (ValueError, TypeError) as e:  # JSONDecodeError, UnicodeDecodeError
            raise ValueError(f"{source}: not a JSON run record ({e})") from None
        return cls.from_dict(data, source=source)


_SERIES = ("residual_time", "residual", "threshold", "observer_margin")


def _kind(value) -> str:
    return {dict: "an object", list: "a list", str: "a string"}.get(type(value), repr(value))


def _number(source, name, value, *, optional=False):
    if value is None and optional:
        return None
    if isinstance(value, bool) or not isinstance(value, int | float):
        raise ValueError(f"{source}: {name} must be a number, got {value!r}")
    return float(value)


def _integer(source, name, value, *, optional=False):
    if value is None and optional:
        return None
    if isinstance(value, bool) or not isinstance(value, int) or value < 0:
        raise ValueError(f"{source}: {name} must be a non-negative integer, got {value!r}")
    return value


def _text(source, name, value, *, optional=True):
    if value is None and optional:
        return None
    if not isinstance(value, str):
        raise ValueError(f"{source}: {name} must be a string, got {value!r}")
    return value


def _series(source, name, value, *, optional=False):
    if value is None and optional:
        return None
    if not isinstance(value, list | tuple):
        raise ValueError(f"{source}: {name} must be a list of numbers, got {_kind(value)}")
    out = []
    for x in value:
        if x is None:
            out.append(math.nan)
        elif isinstance(x, bool) or not isinstance(x, int | float):
            raise ValueError(f"{source}: {name} must be a list of numbers, holds {x!r}")
        else:
            out.append(float(x))
    return tuple(out)


def _diagnosis(source, name, value, *, optional=True):
    if value is None and optional:
        return None
    if not isinstance(value, dict):
        raise ValueError(f"{source}: {name} must be a diagnosis object, got {_kind(value)}")
    try:
        return Diagnosis.from_dict(value)
    except (TypeError, ValueError, KeyError, AttributeError) as e:
        raise ValueError(f"{source}: {name} is not a diagnosis ({e})") from None


def _fault(source, value):
    if value is None:
        return None
    if not isinstance(value, dict):
        raise ValueError(f"{source}: fault must be an object or null, got {_kind(value)}")
    names = {f.name for f in fields(FaultRecord)}
    if set(value) != names:
        raise ValueError(
            f"{source}: fault must have exactly the fields {sorted(names)}, got {sorted(value)}"
        )
    return FaultRecord(
        kind=_text(source, "fault.kind", value["kind"], optional=False),
        actuator=_integer(source, "fault.actuator", value["actuator"]),
        start=_number(source, "fault.start", value["start"]),
        size=_number(source, "fault.size", value["size"]),
        label=_text(source, "fault.label", value["label"], optional=False),
    )


def _digests(source, value):
    if value is None:
        return None
    if not isinstance(value, dict) or not all(
        isinstance(k, str) and isinstance(v, str) for k, v in value.items()
    ):
        raise ValueError(
            f"{source}: commissioning must map file names to digests, got {_kind(value)}"
        )
    return dict(value)


def _checked(data: dict, source: str) -> dict:
    """The constructor arguments of ``data``, each checked (ValueError naming it)."""
    for name in ("index", "status"):
        if name not in data:
            raise ValueError(f"{source}: a run record needs {name!r}")
    status = data["status"]
    if status not in _STATUSES:
        raise ValueError(f"{source}: status must be one of {list(_STATUSES)}, got {status!r}")
    out = {
        "index": _integer(source, "index", data["index"]),
        "status": status,
        "campaign": _text(source, "campaign", data.get("campaign", ""), optional=False),
        "duration": _number(source, "duration", data.get("duration"), optional=True),
        "seed": _integer(source, "seed", data.get("seed"), optional=True),
        "fault": _fault(source, data.get("fault")),
        "diagnosis": _diagnosis(source, "diagnosis", data.get("diagnosis")),
        "observer_diagnosis": _diagnosis(
            source, "observer_diagnosis", data.get("observer_diagnosis")
        ),
        "simulation_time": _number(
            source, "simulation_time", data.get("simulation_time"), optional=True
        ),
        "wall_time": _number(source, "wall_time", data.get("wall_time", 0.0)),
        "error": _text(source, "error", data.get("error")),
        "traceback": _text(source, "traceback", data.get("traceback")),
        "scenario": _text(source, "scenario", data.get("scenario")),
        "commissioning": _digests(source, data.get("commissioning")),
    }
    for name in _SERIES:
        optional = name == "observer_margin"
        default = None if optional else ()
        out[name] = _series(source, name, data.get(name, default), optional=optional)
    if status == "ok":
        for name in ("duration", "diagnosis"):
            if out[name] is None:
                raise ValueError(f"{source}: a run with status 'ok' needs {name!r}")
        lengths = {n: len(out[n]) for n in _SERIES if out[n] is not None}
        if len(set(lengths.values())) > 1:
            raise ValueError(f"{source}: its series differ in length {lengths}")
    elif out["error"] is None:
        raise ValueError(f"{source}: a failed run needs its 'error'")
    return out


def _from_legacy(data: dict, source: str) -> dict:
    """drake_fdi 0.2.0's record dict in this schema's fields."""
    data = dict(data)
    fault = data.get("fault")
    if isinstance(fault, dict):
        try:
            data["fault"] = {
                "kind": fault["kind"],
                "actuator": fault["actuator"],
                "start": fault["start"],
                "size": fault["magnitude"],
                "label": fault["label"],
            }
        except KeyError as e:
            raise ValueError(f"{source}: its fault has no {e.args[0]!r}") from None
    if "observer_residual" in data:
        data["observer_margin"] = data.pop("observer_residual")
    return data
