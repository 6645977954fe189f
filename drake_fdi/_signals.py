"""Sliding-window math x(t) − x(t − T), online (two samples) and offline (a whole log).

Pure numpy: :mod:`drake_fdi._window` wires the online form into Drake delay lines; the
offline form serves recorded logs. Both use the same convention: before the window has
filled (t − T < t0), x(t − T) := x(t0), and linear interpolation between samples.
"""

from __future__ import annotations

import numpy as np

__all__ = ["delayed", "window_start_value", "windowed_difference"]


def window_start_value(s, t0, initial, a_value, a_time, b_value, b_time):
    """c(s) for s = t − T from the two delayed samples (a at a_time ≤ s ≤ b_time, b).

    c(s) := ``initial`` for s ≤ t0 (the window's start: the initial time or a restart);
    a sample taken at or before t0 stands for (t0, ``initial``) (at a restart the delays
    sampled the pre-restart output); b's value while the delays hold their initial zero
    buffers (b_time ≤ a_time); otherwise the linear interpolation between a and b,
    clamped to [a, b]. Values may be floats or arrays.
    """
    if s <= t0:
        return initial
    if a_time <= t0:
        a_value, a_time = initial, t0
    if b_time <= a_time:
        return b_value
    w = (s - a_time) / (b_time - a_time)
    w = 0.0 if w < 0.0 else (1.0 if w > 1.0 else w)
    return a_value + w * (b_value - a_value)


def delayed(t, c, window):
    """Offline c(t − T) on a log, c of shape (N,) or (N, k); c(t − T) := c(t0) before
    the window fills."""
    t = np.asarray(t, dtype=float)
    c = np.asarray(c, dtype=float)
    then_t = np.maximum(t - window, t[0])
    if c.ndim == 1:
        return np.interp(then_t, t, c)
    return np.stack([np.interp(then_t, t, c[:, i]) for i in range(c.shape[1])], axis=1)


def windowed_difference(t, c, window):
    """Offline c(t) − c(t − T) on a log: ``t`` (N,) increasing, ``c`` (N,) or (N, k)."""
    return np.asarray(c, dtype=float) - delayed(t, c, window)
