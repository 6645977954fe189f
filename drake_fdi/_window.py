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

import numpy as np
from pydrake.systems.framework import LeafSystem
from pydrake.systems.primitives import Demultiplexer, DiscreteTimeDelay

from drake_fdi._signals import window_start_value
from drake_fdi._validation import check_finite_positive, check_window

__all__ = [
    "DEFAULT_SAMPLE_PERIOD",
    "DEFAULT_WINDOW_SAMPLE_PERIOD",
    "WindowedCore",
    "add_delay_line",
    "add_window",
    "check_window_samples",
]

#: Default sampling period of the monitor's decisions and isolation (s), binary-exact.
#: Every decision is a Drake discrete update (event handling plus the Python that
#: evaluates the residual, ~70-150 µs on this machine), so deciding at 1 kHz added
#: ~1.3 s to the paper's 20 s run; at 1/128 s it costs ~0.2 s, the decision lags the
#: crossing by at most 7.8 ms and the detection instant is still located to ~1e-5 s by
#: interpolation between the decisions (see FaultDetector).
DEFAULT_SAMPLE_PERIOD = 1.0 / 128.0

#: Default sampling period of the window delay lines (s). The simulator copies the
#: whole discrete state at every update, so a 1 s window sampled at 1 kHz (2 × 1024
#: samples a block) made the monitored run 3× slower; at 1/64 s the lines hold 64
#: samples. W is smooth, so the linear interpolation between samples errs by at most
#: h²/8 · max|dP_f/dt| (≈ 3e-5 J per W/s of fault-power rate), and nothing without a
#: fault (W ≡ 0).
DEFAULT_WINDOW_SAMPLE_PERIOD = 1.0 / 64.0


def check_window_samples(window, sample_period) -> int:
    """T/h, validated: ``window`` a multiple of ``sample_period`` and ≥ 2 samples."""
    check_finite_positive("window", window)
    m = check_window("window", window, sample_period)
    if m < 2:
        raise ValueError(
            f"window must span at least 2 sample periods ({2 * sample_period!r} s), "
            f"got {window!r} s"
        )
    return m


class WindowedCore(LeafSystem):
    """Base of a core LeafSystem whose outputs need its cumulative signals at t − T, and
    that keeps monitoring through invalid measurements.

    Subclasses declare their own inputs, call :meth:`_declare_window` and implement
    ``_cumulative(context) -> sequence | None`` (k values, or None when the current
    measurements cannot give them, e.g. a NaN state) and
    ``_outputs(context, now, then) -> sequence`` (p values) from the cumulative values
    now and at t − T. They may override ``_restart(context, discrete_state, now)``,
    called when monitoring (re)starts, to re-reference their cumulative signals.

    Invalid measurements. The subclass's C++ integrals are gated (their integrands are
    0 while an input is NaN, infinite or absurd, see :func:`~drake_fdi._symbolic.gated`)
    and integrate the invalid time g; its ``validity`` input is [g, ok] (ok = 1 while the
    inputs are valid). The window is *live* while no invalid time has accrued since the
    last (re)start. When measurements turn invalid, the outputs become NaN and the
    ``valid`` output 0 (the integrals no longer describe the robot); at the first check
    (every ``sample_period``) with valid measurements the window restarts there:
    c(t − T) := c(t_restart) until it has refilled, exactly as at the initial time.
    Discrete state ``health`` = [live, g at the (re)start, interruptions, time of the last
    (re)start].
    """

    def _declare_window(self, *, window, sample_period, num_outputs, num_cumulative,
                        prerequisites, validity):  # fmt: skip
        self.window = float(window)
        self.sample_period = float(sample_period)
        self.num_window_samples = check_window_samples(window, sample_period)
        self._p, self._k = num_outputs, num_cumulative
        self._validity = validity
        size = num_outputs + 1 + num_cumulative + 1
        self._lag = self.DeclareVectorInputPort("lagged_sample", size)
        self._lead = self.DeclareVectorInputPort("leading_sample", size)
        # The sample at the (re)start time: [cumulative..., t0].
        self._initial = self.DeclareDiscreteState(num_cumulative + 1)
        self._health = self.DeclareDiscreteState(np.array([0.0, 0.0, 0.0, 0.0]))
        self.DeclareInitializationDiscreteUpdateEvent(self._check)
        self.DeclarePeriodicDiscreteUpdateEvent(sample_period, 0.0, self._check)
        tickets = set(prerequisites) | {
            self._lag.ticket(),
            self._lead.ticket(),
            self._validity.ticket(),
            self.discrete_state_ticket(self._initial),
            self.discrete_state_ticket(self._health),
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

    def _live_cumulative(self, context):
        """The cumulative values, or None when not live or the measurements are invalid."""
        health = context.get_discrete_state(self._health).value()
        if health[0] < 0.5 or self._validity.Eval(context)[0] > health[1]:
            return None
        return self._cumulative(context)

    def _check(self, context, discrete_state):
        live, g_ref, interruptions, restarted = context.get_discrete_state(self._health).value()
        g, ok = self._validity.Eval(context)
        now = self._cumulative(context) if ok > 0.5 else None
        if live > 0.5 and (g > g_ref or now is None):
            live, interruptions = 0.0, interruptions + 1
        elif live < 0.5 and now is None and interruptions == 0:
            interruptions = 1.0  # invalid from the start
        elif live > 0.5:
            self._good_check(context, discrete_state, now)
        if live < 0.5 and now is not None:
            t = context.get_time()
            now = self._restart(context, discrete_state, now) or now
            discrete_state.get_mutable_vector(self._initial).SetFromVector([*now, t])
            live, g_ref, restarted = 1.0, g, t
        discrete_state.get_mutable_vector(self._health).SetFromVector(
            [live, g_ref, interruptions, restarted])

    def _then(self, context, t):
        """The cumulative values at t − T (interpolated between the delayed samples)."""
        s = t - self.window
        initial = context.get_discrete_state(self._initial).value()
        t0 = initial[-1]
        if s <= t0:
            return initial[:-1]
        a = self._lag.Eval(context)
        b = self._lead.Eval(context)
        lo, hi = self._p + 1, self._p + 1 + self._k
        if self._k == 1:  # scalars: this runs once per integrator step under a witness
            return (window_start_value(s, t0, initial[0], a[lo], a[-1], b[lo], b[-1]),)
        return window_start_value(s, t0, initial[:-1], a[lo:hi], a[-1], b[lo:hi], b[-1])

    def _calc_sample(self, context, output):
        t = context.get_time()
        now = self._live_cumulative(context)
        if now is None:
            output.SetFromVector([*[math.nan] * self._p, 0.0, *[math.nan] * self._k, t])
            return
        ok = self._validity.Eval(context)[1]
        output.SetFromVector((*self._outputs(context, now, self._then(context, t)),
                              1.0 if ok > 0.5 else 0.0, *now, t))  # fmt: skip

    def health(self, context) -> dict:
        """The window's record in this core's ``context``: ``live``, ``interruptions``
        (stretches of invalid measurements seen), ``invalid_time`` (s of them) and
        ``restarted`` (the time of the last (re)start)."""
        live, _, interruptions, restarted = context.get_discrete_state(self._health).value()
        return {"live": bool(live > 0.5), "interruptions": int(interruptions),
                "invalid_time": float(self._validity.Eval(context)[0]),
                "restarted": float(restarted)}  # fmt: skip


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
