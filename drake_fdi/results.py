"""The result of a run: every logged signal, its metadata and the monitor's diagnosis.

Pure numpy and JSON: a saved result loads anywhere, without Drake.
"""

from __future__ import annotations

import json
from dataclasses import dataclass, field

import numpy as np

from drake_fdi.diagnosis import CombinedDiagnosis, Diagnosis, combine_diagnoses

__all__ = ["SimulationError", "SimulationResult"]


class SimulationError(RuntimeError):
    """A simulation that could not go on: when it stopped, and the likely cause."""


@dataclass
class SimulationResult:
    """Logged signals of one run: ``result.time`` (N,), ``result[name]`` (N, k).

    ``result.names`` lists the signals; ``metadata`` holds the run's parameters and the
    names the plant gives its parts: ``"pattern_labels"`` (the isolator's patterns, in
    the order of the ``correlation``/``magnitude`` columns), ``"actuator_names"`` and
    ``"position_names"``, ``"faults"`` (the injected faults as plain data, each with its
    ``"label"``), ``"diagnosis"`` (see :attr:`diagnosis`) and, with the momentum observer,
    ``"observer_diagnosis"`` (:attr:`observer_diagnosis`).

    Args:
        time: the sample times (N,) (s).
        data: {signal name: (N, k) array}.
        metadata: plain data (JSON-ready), as above.
    """

    time: np.ndarray
    data: dict
    metadata: dict = field(default_factory=dict)

    @property
    def names(self) -> list[str]:
        """The names of the logged signals."""
        return list(self.data)

    @property
    def pattern_labels(self) -> list[str]:
        """The isolator's pattern labels (empty if the run had no isolator)."""
        return list(self.metadata.get("pattern_labels", []))

    @property
    def diagnosis(self) -> Diagnosis | None:
        """The monitor's verdict at the end of the run (None without a monitor)."""
        data = self.metadata.get("diagnosis")
        return None if data is None else Diagnosis.from_dict(data)

    @property
    def observer_diagnosis(self) -> Diagnosis | None:
        """The momentum observer's verdict (None when the run had no observer)."""
        data = self.metadata.get("observer_diagnosis")
        return None if data is None else Diagnosis.from_dict(data)

    @property
    def combined_diagnosis(self) -> CombinedDiagnosis | None:
        """Both monitors' verdicts by :func:`~drake_fdi.diagnosis.combine_diagnoses`
        (None unless the run had the energy monitor and the observer)."""
        energy, observer = self.diagnosis, self.observer_diagnosis
        if energy is None or observer is None:
            return None
        return combine_diagnoses(energy, observer)

    def __getitem__(self, name: str) -> np.ndarray:
        try:
            return self.data[name]
        except KeyError:
            raise KeyError(f"no signal {name!r}; available: {self.names}") from None

    def __contains__(self, name: str) -> bool:
        return name in self.data

    def monitor_log(self, signals: str = "auto") -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """The log a monitor reads offline: ``(t, x, u)`` with x = [q; v] (N, nq + nv)
        and u the actuation (N, nu), as for :func:`~drake_fdi.offline.analyze_log`,
        :func:`~drake_fdi.identification.identify_energy_model` and the calibrations.

        Args:
            signals: ``"auto"`` (the measured signals ``q_measured``, ``v_measured``,
                ``actuation_measured`` when the run had sensing — what a robot gives —
                else the true ``q``, ``v``, ``commanded_actuation``), ``"measured"`` or
                ``"true"``.
        """
        measured = ("q_measured", "v_measured", "actuation_measured")
        true = ("q", "v", "commanded_actuation")
        if signals not in ("auto", "measured", "true"):
            raise ValueError(f"signals must be 'auto', 'measured' or 'true', got {signals!r}")
        has_measured = all(name in self.data for name in measured)
        if signals == "measured" and not has_measured:
            raise ValueError(
                "signals='measured': the run has no measured signals (simulate it with "
                "sensing), got " + ", ".join(self.names)
            )
        names = measured if signals == "measured" or (signals == "auto" and has_measured) else true
        q, v, u = (self[name] for name in names)
        return self.time, np.hstack([q, v]), u

    def save(self, path) -> None:
        """Writes all signals, ``time`` and the metadata (as JSON) to an ``.npz`` file.

        Args:
            path: the file (numpy adds ``.npz`` when it has no suffix).
        """
        meta = np.array(json.dumps(self.metadata, default=float))
        np.savez_compressed(path, time=self.time, metadata=meta, **self.data)

    @classmethod
    def load(cls, path) -> SimulationResult:
        """Reads a file written by :meth:`save`.

        Args:
            path: the ``.npz`` file.
        """
        with np.load(path) as f:
            data = {k: f[k] for k in f.files if k not in ("time", "metadata")}
            meta = json.loads(str(f["metadata"])) if "metadata" in f.files else {}
            return cls(time=f["time"], data=data, metadata=meta)
