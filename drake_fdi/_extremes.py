"""The largest |residual| of a nominal run as a random variable: thresholds for a stated
false-alarm rate (pure numpy).

One calibration maximum is one draw of a random variable: for exchangeable runs, a new
run exceeds the largest of N calibration maxima with probability 1/(N + 1) (25 % for
N = 3) before any margin. A stated false-alarm rate needs a model of that maximum's tail.
This module fits one to *block maxima*: each run is cut into blocks of ``block`` seconds
and m_ij = max |r| over block j of run i. Block maxima are modelled as Gumbel variables
(the limit law of maxima of light-tailed, weakly dependent samples) of a common scale β
and a location per block:

- several runs of the same motion (``aligned``): the location μ_j of block j is the
  deterministic part the runs share (the model's error along that phase of the motion);
  the runs' deviations from the block means give β (pooled over blocks, N − 1 degrees of
  freedom each);
- one run (or runs of different motions): the blocks are exchangeable, one location.

A new run of the same motion stays below th with probability Π_j G((th − loc_j)/β'),
G(z) = exp(−e^{−z}), loc_j = μ̂_j − γβ (γ Euler's constant, so that the Gumbel's mean is
μ̂_j) and β' = β·√(1 + 1/n), n the number of maxima each location was estimated from (the
prediction's own error). Its complement, the false-alarm rate of one run, and the
threshold for a rate α have closed forms:

    P(alarm | th) = 1 − exp(−k Σ_j exp(−(th − loc_j)/β')),
    th(α) = β'·(log Σ_j exp(loc_j/β') + log k − log(−log(1 − α))),

k = the run's duration over the calibration runs' (a run k times as long is k runs).
Blocks of one run are correlated (a window of T s straddles two blocks of T), which makes
the product over blocks an upper bound of the alarm probability: the stated rate errs on
the safe side. The rate's interval comes from the χ² interval of β² for its degrees of
freedom.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

__all__ = ["MaximumModel", "fit_block_maxima", "runs_to_check"]

#: Euler–Mascheroni γ: the mean of a standard Gumbel variable.
EULER_GAMMA = 0.5772156649015329
#: A fit from fewer degrees of freedom than this says it has too little data.
MIN_DEGREES_OF_FREEDOM = 10


@dataclass(frozen=True)
class MaximumModel:
    """The block-maxima model of a nominal run's largest |r| (see the module's text).

    Attributes:
        locations: loc_j (J) of every block of a run (one entry when not aligned).
        scale: β' (J), the predictive Gumbel scale.
        degrees_of_freedom: of the scale's estimate.
        runs: how many calibration runs it was fitted on.
        blocks: blocks per run (J).
        block: the block length (s).
        duration: one calibration run's duration (s).
        largest: the largest block maximum seen (J).
        aligned: the locations follow the motion's phase (several runs of one motion).
    """

    locations: np.ndarray
    scale: float
    degrees_of_freedom: int
    runs: int
    blocks: int
    block: float
    duration: float
    largest: float
    aligned: bool

    def _log_sum(self, scale: float, locations) -> float:
        z = np.asarray(locations, dtype=float) / scale
        top = float(z.max())
        count = 1 if self.aligned else self.blocks  # one location stands for J blocks
        return top + math.log(float(np.exp(z - top).sum()) * count)

    def _runs(self, duration) -> float:
        return 1.0 if duration is None else float(duration) / self.duration

    def rate(self, threshold: float, *, duration: float | None = None) -> float:
        """P(a nominal run of ``duration`` s, default the calibration runs', alarms at a
        constant ``threshold``)."""
        return self._rate(threshold, self.scale, self.locations, duration)

    def _rate(self, threshold, scale, locations, duration) -> float:
        log_tail = self._log_sum(scale, locations) + math.log(self._runs(duration))
        exponent = log_tail - float(threshold) / scale
        return float(-math.expm1(-math.exp(min(exponent, 700.0))))

    def threshold(self, rate: float, *, duration: float | None = None) -> float:
        """The constant threshold whose predicted false-alarm rate per run of
        ``duration`` s (default the calibration runs') is ``rate`` ∈ (0, 1)."""
        c = -math.log1p(-float(rate))
        return self.scale * (
            self._log_sum(self.scale, self.locations) + math.log(self._runs(duration)) - math.log(c)
        )

    def rate_interval(
        self, threshold: float, *, duration: float | None = None, level: float = 0.95
    ) -> tuple[float, float]:
        """The ``level`` interval of :meth:`rate` at ``threshold`` from the χ² interval
        of the scale's estimate (the locations move with it: loc = mean − γβ)."""
        from scipy.stats import chi2

        dof = max(self.degrees_of_freedom, 1)
        low_q, high_q = (1.0 - level) / 2.0, (1.0 + level) / 2.0
        rates = []
        means = self.locations + EULER_GAMMA * self.scale
        for q in (high_q, low_q):  # a small β (high χ² quantile) gives the low rate
            scale = self.scale * math.sqrt(dof / chi2.ppf(q, dof))
            rates.append(self._rate(threshold, scale, means - EULER_GAMMA * scale, duration))
        return rates[0], rates[1]

    @property
    def enough_data(self) -> bool:
        """True when the scale rests on at least :data:`MIN_DEGREES_OF_FREEDOM`."""
        return self.degrees_of_freedom >= MIN_DEGREES_OF_FREEDOM


def _block_maxima(t, r, block: float, blocks: int) -> np.ndarray:
    """max |r| over each of ``blocks`` blocks of ``block`` s from t[0] (the last block
    takes the rest); NaN for a block without a finite sample."""
    t, r = np.asarray(t, dtype=float), np.abs(np.asarray(r, dtype=float))
    index = np.minimum(((t - t[0]) / block).astype(int), blocks - 1)
    out = np.full(blocks, -np.inf)
    finite = np.isfinite(r)
    np.maximum.at(out, index[finite], r[finite])
    out[~np.isfinite(out)] = np.nan
    return out


def fit_block_maxima(traces, *, block: float, aligned: bool | None = None) -> MaximumModel:
    """The :class:`MaximumModel` of nominal residual traces.

    Args:
        traces: a sequence of (t (N,), r (N,)) of nominal runs (NaN samples skipped).
        block: the block length (s) > 0, e.g. the residual's window.
        aligned: treat the runs as one motion repeated (a location per block); default
            True for two or more runs whose durations agree within a block.

    Raises:
        ValueError: no trace, a run shorter than two blocks, or maxima without spread
            (every block maximum equal: nothing to fit).
    """
    traces = [(np.asarray(t, dtype=float), np.asarray(r, dtype=float)) for t, r in traces]
    if not traces:
        raise ValueError("traces must hold at least one nominal run")
    if not (math.isfinite(block) and block > 0):
        raise ValueError(f"block must be finite and > 0 s, got {block!r}")
    durations = np.array([t[-1] - t[0] for t, _ in traces])
    blocks = int(round(durations.min() / block))
    if blocks < 2:
        raise ValueError(
            f"each run must last at least two blocks of {block:g} s to fit its maxima, "
            f"the shortest lasts {durations.min():.3g} s"
        )
    if aligned is None:
        aligned = len(traces) >= 2 and float(np.ptp(durations)) < block
    maxima = np.array([_block_maxima(t, r, block, blocks) for t, r in traces])  # (N, J)
    if aligned:
        n = np.sum(np.isfinite(maxima), axis=0)
        keep = n >= 2
        means = np.nanmean(maxima[:, keep], axis=0)
        deviations = maxima[:, keep] - means
        dof = int(np.sum(n[keep] - 1))
        per_location = float(np.mean(n[keep])) if keep.any() else 1.0
    else:
        values = maxima[np.isfinite(maxima)]
        means = np.array([values.mean()]) if len(values) else np.zeros(1)
        deviations = values - means[0]
        dof = len(values) - 1
        per_location = float(len(values))
    variance = float(np.nansum(deviations**2)) / max(dof, 1)
    if not variance > 0:
        raise ValueError(
            "the block maxima of the nominal runs do not vary: a tail cannot be fitted "
            "(is the log the model's own simulation?)"
        )
    beta = math.sqrt(6.0 * variance) / math.pi
    scale = beta * math.sqrt(1.0 + 1.0 / per_location)
    return MaximumModel(
        locations=means - EULER_GAMMA * scale,
        scale=scale,
        degrees_of_freedom=dof,
        runs=len(traces),
        blocks=blocks,
        block=float(block),
        duration=float(blocks * block),
        largest=float(np.nanmax(maxima)),
        aligned=bool(aligned),
    )


def runs_to_check(rate: float, *, level: float = 0.95) -> int:
    """Nominal runs without an alarm that bound the rate below ``rate`` at ``level``
    confidence (the rule of three: about 3/rate at 95 %)."""
    return int(math.ceil(math.log(1.0 - level) / math.log1p(-rate)))
