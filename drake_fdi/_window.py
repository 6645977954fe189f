"""Sliding windows x(t) − x(t − T) over continuous signals, for the monitor's blocks.

A windowed block keeps a cumulative signal c(t) (an energy integral) and needs c(t − T).
Its core LeafSystem outputs one vector ``[public outputs..., cumulative..., t]``; two
Drake ``DiscreteTimeDelay`` primitives (C++) sample that vector every ``sample_period``
h and return the samples taken at t_{k−m} and t_{k−m+1}, m = T/h, where t_k is the last
sampling instant. Between the two, c(t − T) is interpolated linearly, so windowed
outputs are continuous in time and exact at the sampling instants (which the default
log period shares). Before the window has filled (t − T < t0), c(t − T) := c(t0).
The interpolation is :func:`drake_fdi._signals.window_start_value`; the same window
on a whole log is :func:`drake_fdi._signals.windowed_difference`.
"""

from __future__ import annotations

import math

from pydrake.systems.framework import LeafSystem
from pydrake.systems.primitives import Demultiplexer, DiscreteTimeDelay

from drake_fdi._signals import window_start_value
from drake_fdi.config import (  # re-exported: the delay lines' limits live with the configs
    DEFAULT_SAMPLE_PERIOD,
    DEFAULT_WINDOW_SAMPLE_PERIOD,
    check_window_samples,
)

__all__ = [
    "DEFAULT_SAMPLE_PERIOD",
    "DEFAULT_WINDOW_SAMPLE_PERIOD",
    "WindowedCore",
    "add_delay_line",
    "add_window",
    "check_window_samples",
]


class WindowedCore(LeafSystem):
    """Base of a core LeafSystem whose outputs need its cumulative signals at t − T, and
    that keeps monitoring through invalid measurements.

    Subclasses declare their own inputs, among them one ``integrals`` port fed by their
    C++ SymbolicVectorSystem whose last entry is the invalid time g (below); they call
    :meth:`_declare_window` and implement ``_cumulative(context, integrals) -> sequence |
    None`` (k values from the evaluated ``integrals``, or None when the current
    measurements are invalid — checked before anything reaches the plant) and
    ``_outputs(context, now, then) -> sequence`` (p values) from the cumulative values
    now and at t − T. They may override ``_restart(context, discrete_state, now)``,
    called when monitoring (re)starts, to re-reference their cumulative signals, and
    ``_good_check(context, discrete_state, now)``.

    Invalid measurements. The subclass's C++ integrals read sanitized inputs (a NaN,
    infinite or absurd entry counts as 0, see :func:`~drake_fdi._symbolic.sanitized`)
    and integrate the invalid time g beside them. The window is *live* while no invalid
    time has accrued since the last (re)start. When measurements turn invalid, the
    outputs become NaN and the ``valid`` output 0 (the integrals no longer describe the
    robot); at the first check (every ``sample_period``) whose measurements are valid and
    were so since the previous check, the window restarts there: c(t − T) := c(t_restart)
    until it has refilled, exactly as at the initial time. One discrete state group holds
    [c(t_restart)..., t_restart, live, g at the (re)start, interruptions, g at the last
    check] (one read per evaluation: this runs once per integrator step under a witness).
    """

    def _declare_window(
        self, *, window, sample_period, num_outputs, num_cumulative, prerequisites, integrals
    ):
        self.window = float(window)
        self.sample_period = float(sample_period)
        self.num_window_samples = check_window_samples(window, sample_period)
        self._p, self._k = num_outputs, num_cumulative
        self._integrals = integrals
        self._invalid_sample = [*[math.nan] * num_outputs, 0.0, *[math.nan] * num_cumulative]
        size = num_outputs + 1 + num_cumulative + 1
        self._lag = self.DeclareVectorInputPort("lagged_sample", size)
        self._lead = self.DeclareVectorInputPort("leading_sample", size)
        self._window_state = self.DeclareDiscreteState(num_cumulative + 5)
        self.DeclareInitializationDiscreteUpdateEvent(self._check)
        self.DeclarePeriodicDiscreteUpdateEvent(sample_period, 0.0, self._check)
        tickets = set(prerequisites) | {
            self._lag.ticket(),
            self._lead.ticket(),
            integrals.ticket(),
            self.discrete_state_ticket(self._window_state),
            self.time_ticket(),
        }
        self.DeclareVectorOutputPort(
            "sample", size, self._calc_sample, prerequisites_of_calc=tickets
        )

    def _restart(self, context, discrete_state, now):
        """Hook: monitoring (re)starts now with cumulative values ``now``; may return the
        re-referenced cumulative values."""

    def _good_check(self, context, discrete_state, now):
        """Hook: a periodic check found the window live with cumulative values ``now``."""

    def _check(self, context, discrete_state):
        k = self._k
        state = context.get_discrete_state(self._window_state).value()
        live, g_ref, interruptions, g_last = state[k + 1 :]
        integrals = self._integrals.Eval(context)
        g = integrals[-1]
        now = self._cumulative(context, integrals)
        if live > 0.5 and (g > g_ref or now is None):
            live, interruptions = 0.0, interruptions + 1
        elif live < 0.5 and now is None and interruptions == 0:
            interruptions = 1.0  # invalid from the start
        elif live > 0.5:
            self._good_check(context, discrete_state, now)
        start = state[: k + 1]
        # (Re)start once the inputs are valid now and were so since the last check (at
        # the initial time g = g_last = 0).
        if live < 0.5 and now is not None and g == g_last:
            now = self._restart(context, discrete_state, now) or now
            start = [*now, context.get_time()]
            live, g_ref = 1.0, g
        discrete_state.get_mutable_vector(self._window_state).SetFromVector(
            [*start, live, g_ref, interruptions, g]
        )

    def _calc_sample(self, context, output):
        # Runs once per integrator step under a witness: one state read, one Eval of the
        # integrals, no Python check of the inputs beyond the subclass's.
        t = context.get_time()
        k = self._k
        state = context.get_discrete_state(self._window_state).value()
        integrals = self._integrals.Eval(context)
        now = None
        if state[k + 1] > 0.5 and integrals[-1] <= state[k + 2]:
            now = self._cumulative(context, integrals)
        if now is None:
            output.SetFromVector(self._invalid_sample + [t])
            return
        s, t0 = t - self.window, state[k]
        if s <= t0:
            then = state[:k]
        else:
            a, b = self._lag.Eval(context), self._lead.Eval(context)
            lo = self._p + 1
            if k == 1:
                then = (window_start_value(s, t0, state[0], a[lo], a[-1], b[lo], b[-1]),)
            else:
                then = window_start_value(
                    s, t0, state[:k], a[lo : lo + k], a[-1], b[lo : lo + k], b[-1]
                )
        output.SetFromVector((*self._outputs(context, now, then), 1.0, *now, t))

    def health(self, context) -> dict:
        """The window's record in this core's ``context``: ``live``, ``interruptions``
        (stretches of invalid measurements seen), ``invalid_time`` (s of them) and
        ``restarted`` (the time of the last (re)start)."""
        state = context.get_discrete_state(self._window_state).value()
        k = self._k
        return {
            "live": bool(state[k + 1] > 0.5),
            "interruptions": int(state[k + 3]),
            "invalid_time": float(self._integrals.Eval(context)[-1]),
            "restarted": float(state[k]),
        }


def add_delay_line(builder, sample_port, *, window, sample_period, size):
    """The two DiscreteTimeDelays of a window: returns their (lagged, leading) outputs,
    the samples taken at t_{k−m} and t_{k−m+1} (t_k the last sampling instant)."""
    m = check_window_samples(window, sample_period)
    lag = builder.AddNamedSystem("lagged_sample", DiscreteTimeDelay(sample_period, m, size))
    lead = builder.AddNamedSystem("leading_sample", DiscreteTimeDelay(sample_period, m - 1, size))
    builder.Connect(sample_port, lag.get_input_port())
    builder.Connect(sample_port, lead.get_input_port())
    return lag.get_output_port(), lead.get_output_port()


def add_window(builder, core: WindowedCore, output_names):
    """Adds the two delays of ``core`` and a demux; returns {name: OutputPort} of the
    public outputs and ``valid``."""
    size = core._p + 1 + core._k + 1
    sample = core.GetOutputPort("sample")
    lagged, leading = add_delay_line(
        builder, sample, window=core.window, sample_period=core.sample_period, size=size
    )
    builder.Connect(lagged, core.GetInputPort("lagged_sample"))
    builder.Connect(leading, core.GetInputPort("leading_sample"))
    demux = builder.AddNamedSystem("outputs", Demultiplexer([1] * size))
    builder.Connect(sample, demux.get_input_port())
    return {name: demux.get_output_port(i) for i, name in enumerate([*output_names, "valid"])}
