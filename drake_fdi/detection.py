"""The detection decision, paper eq. (17): d_E = 1 once |r_E(t)| > th."""

from __future__ import annotations

import math

import numpy as np
from pydrake.systems.framework import LeafSystem

from drake_fdi._validation import check_finite_positive
from drake_fdi._window import DEFAULT_SAMPLE_PERIOD


def crossing_time(times, margins) -> float:
    """The instant where a margin g = |r| − th sampled at ``times`` first turns > 0.

    The last sample is the first with g > 0. The root is located on the quadratic
    through the last three samples (error O(h³) for smooth signals), or the line
    through the last two when only two exist or the quadratic has no root in the
    interval. Offline and in :class:`FaultDetector` alike.
    """
    t = np.asarray(times, dtype=float)
    g = np.asarray(margins, dtype=float)
    t1, t2, g1, g2 = t[-2], t[-1], g[-2], g[-1]
    if not g1 <= 0.0 < g2:
        return float(t2)
    linear = t1 + (t2 - t1) * (-g1) / (g2 - g1)
    if len(t) < 3 or not np.isfinite(g[-3]):
        return float(linear)
    c = np.polyfit(t[-3:] - t2, g[-3:], 2)
    roots = np.roots(c) if abs(c[0]) > 0 else np.array([-c[2] / c[1]])
    roots = roots[np.isreal(roots)].real + t2
    inside = roots[(roots >= t1 - 1e-15) & (roots <= t2 + 1e-15)]
    return float(inside[0]) if len(inside) == 1 else float(linear)


class FaultDetector(LeafSystem):
    """Latched decision |r_E| > th (paper eq. 17) with a precisely located instant.

    .. pydrake_system::

        name: FaultDetector
        input_ports:
        - residual
        - threshold (only when constructed with threshold=None)
        output_ports:
        - detected
        - detection_time

    ``detected`` is 0 until |residual| first exceeds the threshold and 1 from then on
    (latched); ``detection_time`` is NaN until then and the detection instant t_F after.
    Both are state output ports (no Python runs to evaluate them).

    The decision is taken every ``sample_period`` by a Drake periodic event (the
    residual's own sampling instants by default). The instant of the crossing is then
    located between the samples on the quadratic through the last three margins
    g = |r_E| − th (:func:`crossing_time`): its error is O(h³ g'''/g'), far below the
    period (~1e-9 s on the paper's runs), without a witness function whose evaluation
    at every integrator step would double the cost of the simulation.

    Args:
        threshold: a constant th > 0, or None to read it from the ``threshold`` port.
        sample_period: period (s) of the decision.
    """

    def __init__(self, *, threshold: float | None = None,
                 sample_period: float = DEFAULT_SAMPLE_PERIOD):  # fmt: skip
        super().__init__()
        if threshold is not None:
            threshold = check_finite_positive("threshold", threshold)
        self.threshold = threshold
        self.sample_period = check_finite_positive("sample_period", sample_period)
        self._residual = self.DeclareVectorInputPort("residual", 1)
        self._threshold = self.DeclareVectorInputPort("threshold", 1) if threshold is None else None
        self._detected = self.DeclareDiscreteState(1)
        self._time = self.DeclareDiscreteState(np.array([math.nan]))
        # The last two (time, margin) samples, oldest first.
        self._history = self.DeclareDiscreteState(np.array([math.nan] * 4))
        self.DeclareStateOutputPort("detected", self._detected)
        self.DeclareStateOutputPort("detection_time", self._time)
        self.DeclarePeriodicDiscreteUpdateEvent(self.sample_period, 0.0, self._update)

    def _margin(self, context) -> float:
        th = self.threshold if self._threshold is None else self._threshold.Eval(context)[0]
        return abs(self._residual.Eval(context)[0]) - th

    def _update(self, context, discrete_state):
        if context.get_discrete_state(self._detected).GetAtIndex(0) > 0.5:
            return
        t = context.get_time()
        g = self._margin(context)
        h = context.get_discrete_state(self._history).value()
        if g > 0.0:
            times = [h[0], h[2], t] if np.isfinite(h[0]) else [h[2], t]
            margins = [h[1], h[3], g] if np.isfinite(h[0]) else [h[3], g]
            t_f = crossing_time(times, margins) if np.isfinite(h[2]) else t
            discrete_state.get_mutable_vector(self._detected).SetAtIndex(0, 1.0)
            discrete_state.get_mutable_vector(self._time).SetAtIndex(0, t_f)
        discrete_state.get_mutable_vector(self._history).SetFromVector([h[2], h[3], t, g])
