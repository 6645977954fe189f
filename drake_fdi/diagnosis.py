"""What the monitor concludes: the isolator's status codes and a run's diagnosis.

Pure Python (no Drake), so that logs, results files and the command line can read a
diagnosis without building a diagram.
"""

from __future__ import annotations

import math
from dataclasses import asdict, dataclass, replace
from enum import IntEnum

from drake_fdi.faults import describe_pattern

__all__ = ["CombinedDiagnosis", "Diagnosis", "Status", "combine_diagnoses"]


class Status(IntEnum):
    """The values of :class:`~drake_fdi.isolation.FaultIsolator`'s ``status`` output."""

    #: No detection yet.
    NO_FAULT = 0
    #: Detected; the isolation horizon has not ended (outputs follow σ > th1 live).
    ISOLATING = 1
    #: The final fit explains the residual with the isolated patterns.
    ISOLATED = 2
    #: The final fit does not explain the residual: a fault outside the pattern set.
    UNKNOWN = 3

    @property
    def label(self) -> str:
        """``"no fault"``, ``"isolating"``, ``"isolated"`` or ``"unknown"``."""
        return self.name.lower().replace("_", " ")


@dataclass(frozen=True)
class Diagnosis:
    """The monitor's verdict on one run (or on the run so far).

    Attributes:
        detection_time: t_F (s), or None when nothing was detected.
        status: the isolation outcome, or None when the monitor has no isolator. For a
            ``partial`` diagnosis, the outcome the final rule gives on the data seen.
        partial: the run ended before the isolation horizon: the decision uses
            ``seen`` s of data after t_F instead of ``horizon`` s.
        seen: seconds of data after t_F that the isolation used.
        horizon: the isolator's T_F (s), or None without an isolator.
        labels: the pattern labels, e.g. ``("J1-f1", "J1-f2", ...)``.
        correlation: σ (eq. 23) per pattern.
        isolated: per pattern, whether it is isolated.
        magnitude: K per pattern, (24)/(25) over the isolated set, 0 elsewhere.
        best_fit: the non-negative least-squares magnitudes over all patterns — what
            the monitor thinks, also when it reports ``unknown``.
        fit_quality: uncentred R² of ``best_fit`` (1 = the patterns explain the
            residual exactly).
        bounds: per pattern, the largest magnitude its fault kind admits (1 for f2,
            eq. 12; the actuator's effort limit for f1; ``inf`` for none): every
            magnitude and best fit lies in [0, bound]. A best fit at its bound on an
            *unknown* verdict says that only an impossible magnitude would have fitted
            (a model mismatch, or a fault of another kind); an isolated f2 at K = 1 is
            a complete power loss. Empty when not known (an older record).
        interruptions: stretches of invalid measurements (NaN, inf, absurd values) the
            monitor paused for; 0 when the data was valid throughout.
        invalid_time: seconds of invalid measurements.
        resumed: when monitoring last resumed after invalid measurements (s), or None.
        extrapolation: the largest predicted model error of the run's windows as a
            multiple of the one its commissioning covered (s/s₀,
            :mod:`drake_fdi.uncertainty`); above
            :data:`~drake_fdi.uncertainty.EXTRAPOLATING` the robot moved where its model
            was not commissioned (the band grew there). None without a model
            uncertainty or s₀.
        extrapolation_at_detection: the largest s/s₀ up to the detection (None without
            a detection, a model uncertainty or s₀): above
            :data:`~drake_fdi.uncertainty.EXTRAPOLATING` the residual left its band on
            a motion its model was not commissioned on, and
            :func:`combine_diagnoses` sets that detection aside.
    """

    detection_time: float | None = None
    status: Status | None = None
    partial: bool = False
    seen: float = 0.0
    horizon: float | None = None
    labels: tuple[str, ...] = ()
    correlation: tuple[float, ...] = ()
    isolated: tuple[bool, ...] = ()
    magnitude: tuple[float, ...] = ()
    best_fit: tuple[float, ...] = ()
    fit_quality: float = 0.0
    bounds: tuple[float, ...] = ()
    interruptions: int = 0
    invalid_time: float = 0.0
    resumed: float | None = None
    extrapolation: float | None = None
    extrapolation_at_detection: float | None = None

    @property
    def detected_extrapolating(self) -> bool:
        """True when the residual left its band after the run had moved where its model
        was not commissioned (``extrapolation_at_detection`` above
        :data:`~drake_fdi.uncertainty.EXTRAPOLATING`): the alarm may be the model's."""
        from drake_fdi.uncertainty import EXTRAPOLATING

        return (
            self.extrapolation_at_detection is not None
            and self.extrapolation_at_detection > EXTRAPOLATING
        )

    @property
    def extrapolating(self) -> bool:
        """True when the run moved where its model was not commissioned
        (``extrapolation`` above :data:`~drake_fdi.uncertainty.EXTRAPOLATING`)."""
        from drake_fdi.uncertainty import EXTRAPOLATING

        return self.extrapolation is not None and self.extrapolation > EXTRAPOLATING

    @property
    def detected(self) -> bool:
        """True when the residual left its band."""
        return self.detection_time is not None

    @property
    def isolated_faults(self) -> dict[str, float]:
        """{label: magnitude} of the isolated patterns (empty when nothing was isolated,
        e.g. nothing detected)."""
        if not self.isolated:
            return {}
        return {
            lab: k
            for lab, k, i in zip(self.labels, self.magnitude, self.isolated, strict=True)
            if i
        }

    @property
    def best_fit_faults(self) -> dict[str, float]:
        """{label: magnitude} of the patterns with a non-zero best-fit magnitude (empty
        when there was no fit)."""
        if not self.best_fit:
            return {}
        return {lab: k for lab, k in zip(self.labels, self.best_fit, strict=True) if k > 0}

    def summary(self) -> str:
        """One line for people, e.g. ``fault detected at 10.0020 s; isolated: J1-f1
        (J1: increased resistance, K = 10.14)``."""
        return self._verdict() + self._data_note()

    def _data_note(self) -> str:
        model = (
            f"; extrapolating: the model's predicted error reached {self.extrapolation:.3g} x "
            "the commissioned one (the band grew with it)"
            if self.extrapolating
            else ""
        )
        if not self.interruptions:
            return model
        stretches = "stretch" if self.interruptions == 1 else "stretches"
        resumed = (
            f", monitoring resumed at {self.resumed:.4f} s"
            if self.resumed is not None
            else ", monitoring not resumed"
        )
        return (
            f"; invalid measurements: {self.interruptions} {stretches}, "
            f"{self.invalid_time:.3g} s{resumed}" + model
        )

    def _verdict(self) -> str:
        if not self.detected:
            return "no fault detected"
        text = f"fault detected at {self.detection_time:.4f} s"
        if self.status is None:
            return text

        bounds = dict(zip(self.labels, self.bounds, strict=False))

        def at_bound(lab, k) -> bool:
            bound = bounds.get(lab, math.inf)
            return math.isfinite(bound) and k >= bound * (1.0 - 1e-6)

        def listing(faults, *, isolated: bool):
            items = []
            for lab, k in faults.items():
                note = ""
                if at_bound(lab, k):
                    complete = isolated and lab.endswith("-f2")
                    note = ": a complete power loss" if complete else " at the bound"
                items.append(f"{lab} ({describe_pattern(lab)}, K = {k:.4g}{note})")
            return ", ".join(items)

        if self.status == Status.ISOLATED:
            text += f"; isolated: {listing(self.isolated_faults, isolated=True)}"
        elif self.status == Status.UNKNOWN:
            best = listing(self.best_fit_faults, isolated=False) or "none"
            if any(at_bound(lab, k) for lab, k in self.best_fit_faults.items()):
                text += (
                    "; unknown fault: no single actuator fault fits the residual within "
                    f"the magnitudes its kind admits (best fit: {best}; R² = "
                    f"{self.fit_quality:.3f}): a model mismatch, or a fault of another kind?"
                )
            else:
                text += (
                    f"; unknown fault: the patterns explain R² = {self.fit_quality:.3f} of "
                    f"the residual (best fit: {best})"
                )
        else:
            text += f"; {self.status.label}"
        if self.partial:
            text += (
                f" [partial: the run ended {self.seen:.3g} s into the "
                f"{self.horizon:g} s isolation horizon]"
            )
        return text

    def with_health(self, health: dict) -> Diagnosis:
        """This verdict with a monitor's record of its data: ``interruptions``,
        ``invalid_time`` and ``resumed`` from ``health`` (keys ``interruptions``,
        ``invalid_time``, ``live``, ``restarted``), and ``extrapolation`` (and
        ``extrapolation_at_detection``) when it has them. The one place the sampled
        kernel and the continuous monitor attach them.

        Args:
            health: a monitor's health record (e.g. :meth:`~drake_fdi.kernel.
                MonitorKernel.health`).
        """
        diagnosis = self
        if "extrapolation" in health:
            diagnosis = replace(
                diagnosis,
                extrapolation=health["extrapolation"],
                extrapolation_at_detection=health.get("extrapolation_at_detection"),
            )
        if not health["interruptions"] and not health["invalid_time"]:
            return diagnosis
        resumed = health["restarted"] if health["live"] and health["interruptions"] else None
        return replace(
            diagnosis,
            interruptions=max(health["interruptions"], 1),
            invalid_time=health["invalid_time"],
            resumed=resumed,
        )

    def to_dict(self) -> dict:
        """Plain data (JSON-ready; status as its label)."""
        out = asdict(self)
        out["status"] = None if self.status is None else self.status.label
        out["bounds"] = [b if math.isfinite(b) else None for b in self.bounds]  # JSON: no inf
        return out

    @classmethod
    def from_dict(cls, data: dict) -> Diagnosis:
        """The inverse of :meth:`to_dict`.

        Args:
            data: a dict of :meth:`to_dict` (status by its label; a detection time that
                is None or not finite reads as None).
        """
        data = dict(data)
        status = data.get("status")
        if status is not None:
            data["status"] = Status[status.upper().replace(" ", "_")]
        for key in ("labels", "correlation", "isolated", "magnitude", "best_fit"):
            data[key] = tuple(data.get(key, ()))
        data["bounds"] = tuple(math.inf if b is None else float(b) for b in data.get("bounds", ()))
        t = data.get("detection_time")
        data["detection_time"] = None if t is None or not math.isfinite(t) else float(t)
        return cls(**data)


@dataclass(frozen=True)
class CombinedDiagnosis:
    """The energy monitor and the momentum observer on one run, by one rule
    (:func:`combine_diagnoses`).

    Args:
        diagnosis: the combined verdict: the first detection of the two, the isolation of
            ``isolated_by``.
        detected_by: ``"energy"``, ``"observer"``, ``"both"`` (at the same instant) or
            None (neither detected).
        isolated_by: the monitor whose isolation the verdict takes (``"observer"``,
            ``"energy"``) or None (neither isolated).
        disagreement: when both isolated different faults, what each concluded (e.g.
            ``"energy: J1-f2 (K = 0.05); observer: J2-f2 (K = 0.05)"``); None otherwise.
        set_aside: when the energy monitor's detection came on a motion its model was not
            commissioned on (:attr:`Diagnosis.detected_extrapolating`), what was set
            aside; None otherwise.
    """

    diagnosis: Diagnosis
    detected_by: str | None = None
    isolated_by: str | None = None
    disagreement: str | None = None
    set_aside: str | None = None

    def summary(self) -> str:
        """One line: the combined verdict, who detected and isolated, any disagreement."""
        text = self.diagnosis.summary()
        names = {"energy": "energy monitor", "observer": "observer", "both": "both monitors"}
        if self.detected_by:
            text += f" [detected by the {names[self.detected_by]}"
            text += f"; isolated by the {names[self.isolated_by]}]" if self.isolated_by else "]"
        if self.disagreement:
            text += f" [they disagree: {self.disagreement}]"
        if self.set_aside:
            text += f" [set aside: {self.set_aside}]"
        return text


def combine_diagnoses(energy: Diagnosis, observer: Diagnosis) -> CombinedDiagnosis:
    """The one rule that combines the energy monitor's and the observer's verdicts.

    Detection: the first of the two (t_F the earlier). Isolation: where both isolated,
    the simpler verdict — the one naming fewer faults — and on a tie the observer's (one
    residual per joint tells joints apart); where one isolated, that one; otherwise the
    conclusion of the monitor that detected first (e.g. *unknown*). The observer's
    residuals are coupled through the model's mass matrix: with an identified model its
    verdict on a UR5 named three to six faults for one loss of efficiency, while the energy
    monitor named the one. When both isolated, and different faults, ``disagreement``
    says what each concluded.

    An energy detection that came after the run had moved where the energy model was not
    commissioned (:attr:`Diagnosis.detected_extrapolating`) is set aside (``set_aside``
    says so): the observer alone decides. On the motions of docs/identification.md that
    left the commissioned range, every such energy alarm on a nominal run was the
    model's or the sensing chain's.

    Args:
        energy: the energy monitor's diagnosis.
        observer: the momentum observer's, on the same run (same pattern labels).
    """
    set_aside = None
    if energy.detected and energy.detected_extrapolating:
        set_aside = (
            f"the energy monitor's detection at {energy.detection_time:.4f} s, on a motion "
            f"its model was not commissioned on (predicted model error "
            f"{energy.extrapolation_at_detection:.3g} x the commissioned one)"
        )
        energy = replace(
            energy,
            detection_time=None,
            status=None if energy.status is None else Status.NO_FAULT,
            isolated=tuple(False for _ in energy.isolated),
            magnitude=tuple(0.0 for _ in energy.magnitude),
        )
    combined = _combined(energy, observer)
    return replace(combined, set_aside=set_aside) if set_aside else combined


def _combined(energy: Diagnosis, observer: Diagnosis) -> CombinedDiagnosis:
    """:func:`combine_diagnoses`' rule on the verdicts it keeps."""
    detected = [
        (d.detection_time, name)
        for name, d in (("energy", energy), ("observer", observer))
        if d.detected
    ]
    if not detected:
        return CombinedDiagnosis(replace(observer, detection_time=None, status=Status.NO_FAULT))
    first = min(t for t, _ in detected)
    by = [name for t, name in detected if t == first]
    detected_by = by[0] if len(by) == 1 else "both"
    isolated = {
        name: d for name, d in (("observer", observer), ("energy", energy)) if d.isolated_faults
    }
    if isolated:
        # the fewest faults named; the observer first on a tie (min keeps the first)
        isolated_by = min(isolated, key=lambda name: len(isolated[name].isolated_faults))
        chosen = isolated[isolated_by]
    else:
        isolated_by = None
        chosen = energy if detected_by in ("energy", "both") else observer
    disagreement = None
    if len(isolated) == 2 and set(energy.isolated_faults) != set(observer.isolated_faults):

        def said(d):
            return ", ".join(f"{k} (K = {v:.3g})" for k, v in d.isolated_faults.items())

        disagreement = f"energy: {said(energy)}; observer: {said(observer)}"
    return CombinedDiagnosis(
        replace(chosen, detection_time=first),
        detected_by=detected_by,
        isolated_by=isolated_by,
        disagreement=disagreement,
    )
