"""The detection decision, paper eq. (17): d_E = 1 once |r_E(t)| > th."""

import math

import numpy as np
from pydrake.systems.framework import (
    LeafSystem,
    UnrestrictedUpdateEvent,
    WitnessFunctionDirection,
)

from drake_fdi._validation import check_finite_positive, configured
from drake_fdi.config import DetectorConfig

__all__ = ["DetectorConfig", "FaultDetector", "crossing_time"]


def crossing_time(times, margins) -> float:
    """The instant where a margin g = |r| − th sampled at ``times`` first turns > 0.

    The last sample is the first with g > 0. The root is located on the quadratic
    through the last three samples (error O(h³) for smooth signals), or the line
    through the last two when only two exist or the quadratic has no root in the
    interval. Offline and in :class:`FaultDetector` alike.

    Args:
        times: the decision instants (k,), k ≥ 2, increasing.
        margins: g at those instants (k,); g[-2] ≤ 0 < g[-1] locates the crossing between
            the last two (otherwise the last instant is returned).

    Raises:
        ValueError: arrays of other shapes or fewer than two samples.
    """
    t = np.asarray(times, dtype=float)
    g = np.asarray(margins, dtype=float)
    if t.ndim != 1 or t.shape != g.shape or len(t) < 2:
        raise ValueError(
            f"times and margins must be 1-D arrays of the same length >= 2, got shapes "
            f"{t.shape} and {g.shape}"
        )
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
    """Latched decision |r_E| > th (paper eq. 17), located to the integrator's accuracy.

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
    Both are state output ports (no Python runs to evaluate them). A NaN residual or
    threshold (invalid measurements, see :class:`~drake_fdi.energy.EnergyResidual`)
    decides nothing.

    Localization (``localization=``):

    - ``"witness"`` (default): a Drake witness function th − |r_E| makes the simulator
      isolate the crossing to its witness tolerance (set by the integrator's accuracy;
      ~1e-9 s here), and an unrestricted update latches the decision there. Drake sizes
      that isolation from the accuracy in the context, and with an error-controlled
      integrator (its default Simulator's) it cannot run without one, so the detector
      checks at initialization that the accuracy is set and otherwise raises a
      RuntimeError saying what to call:
      ``simulator.get_mutable_context().SetAccuracy(accuracy)`` (or use
      :meth:`~drake_fdi.experiment.ExperimentDiagram.create_simulator`). The guard is
      evaluated at the end of every integrator step (and memoized for the start of the
      next): one residual evaluation per step (20 480 steps on the paper's 20 s run; the
      cost, with the continuous chain:
      ``benchmarks/results/monitor_overhead.json["arm"]["continuous_witness"]["cpu"]`` against
      ``benchmarks/results/monitor_overhead.json["arm"]["continuous_sampled"]["cpu"]``).
      After the detection the witness is withdrawn.
    - ``"sampled"``: the decision is taken every ``sample_period`` by a periodic event
      and the instant is interpolated between the last samples (:func:`crossing_time`).
      Cheaper when nothing else evaluates the residual, but off by up to a fraction of
      the period where the residual has a kink between two decisions (a fault onset).

    Args:
        config: a :class:`DetectorConfig` (default: its defaults).
        threshold: a constant th > 0, or None to read it from the ``threshold`` port.
        **options: fields of :class:`DetectorConfig` (``localization``,
            ``sample_period``) overriding ``config``'s.
    """

    def __init__(
        self, config: DetectorConfig | None = None, *, threshold: float | None = None, **options
    ):
        super().__init__()
        config = configured(DetectorConfig, config, options, who="FaultDetector")
        if threshold is not None:
            threshold = check_finite_positive("threshold", threshold)
        self.config = config
        self.threshold = threshold
        self.localization = localization = config.localization
        self.sample_period = config.sample_period
        self._residual = self.DeclareVectorInputPort("residual", 1)
        self._threshold = self.DeclareVectorInputPort("threshold", 1) if threshold is None else None
        self._detected = self.DeclareDiscreteState(1)
        self._time = self.DeclareDiscreteState(np.array([math.nan]))
        self.DeclareStateOutputPort("detected", self._detected)
        self.DeclareStateOutputPort("detection_time", self._time)
        if localization == "witness":
            self._witness = self.MakeWitnessFunction(
                "|r_E| reaches th",
                WitnessFunctionDirection.kPositiveThenNonPositive,
                self._guard,
                UnrestrictedUpdateEvent(self._on_crossing),
            )
            # No initial check: W(t0) = 0 by definition, so |r_E(t0)| = 0 < th.
            self._memo_key, self._memo_value = None, 0.0
            self.DeclareInitializationPublishEvent(self._initialize_witness)
        else:
            self._witness = None
            # The last two (time, margin) samples, oldest first.
            self._history = self.DeclareDiscreteState(np.array([math.nan] * 4))
            self.DeclarePeriodicDiscreteUpdateEvent(self.sample_period, 0.0, self._update)

    def _margin(self, context) -> float:
        th = self.threshold if self._threshold is None else self._threshold.Eval(context)[0]
        return abs(self._residual.Eval(context)[0]) - th

    def _is_latched(self, context) -> bool:
        return context.get_discrete_state(self._detected).GetAtIndex(0) > 0.5

    # -- witness localization ---------------------------------------------------------
    def DoGetWitnessFunctions(self, context):
        if self._witness is None or self._is_latched(context):
            return []
        return [self._witness]

    def _guard(self, context):
        # The simulator evaluates every witness at the end of a step and again at the
        # start of the next, at the same time on the same continuous state; the margin is
        # a function of those, so it is computed once per (context, time). The memo is
        # reset by the initialization event.
        key = (id(context), context.get_time())
        if key != self._memo_key:
            self._memo_key = key
            value = -self._margin(context)
            # NaN: invalid measurements, nothing to decide (the residual says so).
            self._memo_value = value if value == value else 1.0
        return self._memo_value

    def _initialize_witness(self, context):
        if context.get_accuracy() is None:
            raise RuntimeError(
                "FaultDetector (localization='witness') locates |r_E| = th with a Drake "
                "witness function, and Drake's simulator needs the context's accuracy to "
                "isolate it: call simulator.get_mutable_context().SetAccuracy(1e-5) (the "
                "SimulatorConfig's accuracy) before Initialize()/AdvanceTo(), or build the "
                "detector with localization='sampled'"
            )
        self._memo_key = None  # a new simulation may revisit a time

    def _on_crossing(self, context, event, state):
        if not self._is_latched(context):
            discrete = state.get_mutable_discrete_state()
            discrete.get_mutable_vector(self._detected).SetAtIndex(0, 1.0)
            discrete.get_mutable_vector(self._time).SetAtIndex(0, context.get_time())

    # -- sampled localization ---------------------------------------------------------
    def _update(self, context, discrete_state):
        if self._is_latched(context):
            return
        t = context.get_time()
        g = self._margin(context)
        if g != g:  # invalid measurements: no decision, and no interpolation across them
            discrete_state.get_mutable_vector(self._history).SetFromVector([math.nan] * 4)
            return
        h = context.get_discrete_state(self._history).value()
        if g > 0.0:
            times = [h[0], h[2], t] if np.isfinite(h[0]) else [h[2], t]
            margins = [h[1], h[3], g] if np.isfinite(h[0]) else [h[3], g]
            t_f = crossing_time(times, margins) if np.isfinite(h[2]) else t
            discrete_state.get_mutable_vector(self._detected).SetAtIndex(0, 1.0)
            discrete_state.get_mutable_vector(self._time).SetAtIndex(0, t_f)
        discrete_state.get_mutable_vector(self._history).SetFromVector([h[2], h[3], t, g])
