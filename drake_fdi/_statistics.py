"""Streaming statistics and fits of the isolation stage, eqs. (23)–(25) (pure numpy).

Written once for the FaultIsolator block (which keeps the sums n, Σr, Σr², Σe, Σre,
Σeeᵀ in its discrete state and never buffers samples) and for offline analysis of logs
(which computes the same sums from whole arrays with :func:`sums_of`).
"""

from __future__ import annotations

import math
from typing import NamedTuple

import numpy as np
from scipy.optimize import lsq_linear, nnls

from drake_fdi.diagnosis import Status

__all__ = [
    "Decision",
    "accumulate",
    "accumulate_block",
    "at_bounds",
    "correlations_from_sums",
    "isolate_from_sums",
    "least_squares_from_sums",
    "nonnegative_fit_from_sums",
    "noise_level",
    "num_sums",
    "sample_signals",
    "sample_times",
    "sums_of",
    "unpack",
]


def correlations_from_sums(n, s_r, s_rr, s_e, s_ee_diag, s_re) -> np.ndarray:
    """σ of eq. (23) for every pattern from the streaming sums; 0 where undefined."""
    num = n * s_re - s_r * s_e
    den_r = n * s_rr - s_r * s_r
    den_e = n * s_ee_diag - s_e * s_e
    den = np.sqrt(np.maximum(den_r, 0.0) * np.maximum(den_e, 0.0))
    with np.errstate(invalid="ignore", divide="ignore"):
        sigma = np.where(den > 1e-300, num / np.where(den > 0, den, 1.0), 0.0)
    return np.clip(sigma, -1.0, 1.0)


def least_squares_from_sums(gram, s_re, subset, upper=None) -> np.ndarray:
    """Magnitudes K minimizing Σ(r − Σ K_l e_l)² over ``subset`` (eq. 25), 0 elsewhere.

    ``upper`` (m,): the admissible set 0 ≤ K ≤ ``upper`` of every pattern (``inf`` for
    no upper bound; see :attr:`~drake_fdi.patterns.FaultPatterns.upper_bounds`): the
    least squares within it (bounded-variable least squares). None: unbounded.
    """
    k = np.zeros(len(s_re))
    idx = np.flatnonzero(subset)
    if not len(idx):
        return k
    g, b = gram[np.ix_(idx, idx)], s_re[idx]
    if upper is None:
        k[idx] = np.linalg.lstsq(g, b, rcond=None)[0]
    else:
        k[idx] = _bounded_fit(g, b, np.asarray(upper, dtype=float)[idx])
    return k


def _bounded_fit(gram, s_re, upper) -> np.ndarray:
    """argmin KᵀGK − 2 s_reᵀK over 0 ≤ K ≤ ``upper`` (NNLS where nothing is bounded above).

    ‖r − EK‖² = s_rr − 2 s_reᵀK + KᵀGK = ‖LᵀK − L⁻¹s_re‖² + const (G = LLᵀ, scaled to a
    unit diagonal so that the factorization holds for nearly collinear patterns)."""
    m = len(s_re)
    scale = np.sqrt(np.maximum(np.diag(gram), 1e-300))
    g = gram / np.outer(scale, scale) + 1e-12 * np.eye(m)
    lower = np.linalg.cholesky(g)
    rhs = np.linalg.solve(lower, s_re / scale)
    if np.isfinite(upper).any():
        fit = lsq_linear(lower.T, rhs, bounds=(np.zeros(m), upper * scale), method="bvls")
        k_scaled = np.clip(fit.x, 0.0, upper * scale)
    else:
        k_scaled, _ = nnls(lower.T, rhs)
    return k_scaled / scale


def nonnegative_fit_from_sums(gram, s_re, s_rr, upper=None):
    """Non-negative least squares of r on all patterns from sums, within ``upper``
    (m,) when given (0 ≤ K ≤ upper): (K, uncentred R²)."""
    m = len(s_re)
    bound = np.full(m, np.inf) if upper is None else np.asarray(upper, dtype=float)
    k = _bounded_fit(gram, s_re, bound)
    ssr = s_rr - 2.0 * s_re @ k + k @ gram @ k
    r2 = 1.0 - ssr / s_rr if s_rr > 0 else 0.0
    return k, float(r2)


def at_bounds(magnitude, upper) -> np.ndarray:
    """Per pattern, whether ``magnitude`` sits at its admissible upper bound (a fit that
    wanted more than the fault kind allows, or a complete power loss)."""
    k, u = np.asarray(magnitude, dtype=float), np.asarray(upper, dtype=float)
    return np.isfinite(u) & (k > 0) & (k >= u * (1.0 - 1e-6))


class Decision(NamedTuple):
    """What the isolation rule concludes from the sums (one entry per pattern).

    ``sigma`` σ (23); ``isolated`` bool; ``magnitude`` K of the isolated patterns by
    (24)/(25), 0 elsewhere; ``status`` a :class:`~drake_fdi.diagnosis.Status`;
    ``best_fit`` the non-negative least-squares magnitudes over all patterns and
    ``fit_quality`` its uncentred R² (what the monitor thinks, also when it says
    *unknown*).
    """

    sigma: np.ndarray
    isolated: np.ndarray
    magnitude: np.ndarray
    status: Status
    best_fit: np.ndarray
    fit_quality: float


#: With a noise estimate, a pattern enters the fit only if it lowers the residual's sum
#: of squares by at least this many times the noise's mean square (a 3σ test).
NOISE_SIGNIFICANCE = 9.0


def _forward_selection(gram, s_re, s_rr, noise, upper):
    """Stepwise fit within 0 ≤ K ≤ ``upper``: add the pattern that lowers the sum of
    squares most, while it lowers it by ≥ NOISE_SIGNIFICANCE × noise. Returns the path,
    [(K, SSR)] after each pattern entered (the empty fit first)."""
    m = len(s_re)
    chosen: list[int] = []
    k, ssr = np.zeros(m), s_rr
    path = [(k, ssr)]
    while len(chosen) < m:
        best = None
        for j in set(range(m)) - set(chosen):
            idx = chosen + [j]
            kj, r2 = nonnegative_fit_from_sums(gram[np.ix_(idx, idx)], s_re[idx], s_rr, upper[idx])
            if kj[-1] > 0 and (best is None or (1 - r2) * s_rr < best[2]):
                best = (idx, kj, (1 - r2) * s_rr)
        if best is None or ssr - best[2] < NOISE_SIGNIFICANCE * noise:
            break
        chosen, ssr = best[0], best[2]
        k = np.zeros(m)
        k[chosen] = best[1]
        path.append((k, ssr))
    return path


def isolate_from_sums(
    n,
    s_r,
    s_rr,
    s_e,
    s_re,
    gram,
    *,
    correlation_threshold,
    significance,
    fit_threshold,
    final: bool,
    noise: float = 0.0,
    single: str = "ratio",
    upper=None,
    parsimony: float = 0.0,
) -> Decision:
    """The isolation decision from streaming sums (see :mod:`drake_fdi.isolation`).

    While isolating (``final`` False) the paper's rule σ > th1 (eq. 23), magnitudes by
    (24)/(25) over those, and no fit (``best_fit`` 0, R² 0: it runs once, at the end,
    as offline); at the end of the horizon (``final``) the non-negative fit: the
    patterns explaining at least ``significance`` of ‖Δr‖ if the fit reaches R² ≥
    ``fit_threshold``, else *unknown*.

    ``noise`` > 0: the mean square of one observation of the residual without a fault
    (sensor noise and model error, estimated before the detection). The fit is then
    stepwise: a pattern enters only if it lowers the sum of squares by at least
    NOISE_SIGNIFICANCE × ``noise`` (noise alone fits a spurious pattern by ~``noise``),
    and R² is of the part above the noise: 1 − (SSR − n·ν)/(s_rr − n·ν) with ν =
    min(``noise``, SSR/n) — a fit that leaves only noise-sized residual is complete,
    one that leaves more is short of it (fit_quality reports this R²).

    ``single``: while isolating, the magnitude of a single isolated pattern, ``"ratio"``
    of sums (24) or ``"least_squares"`` (25) (the observer: its residual and patterns
    change sign, so their sums cancel). At the end of the horizon the magnitudes are
    (25) over the isolated set.

    ``upper`` (m,): every pattern's admissible magnitudes are 0 ≤ K ≤ ``upper``
    (:attr:`~drake_fdi.patterns.FaultPatterns.upper_bounds`; None: unbounded above).
    Every fit and every magnitude stays inside that set: the final fit is bounded least
    squares, so a residual that only a magnitude the fault kind forbids would explain
    (a loss of efficiency of 530 %) is fitted at the bound, explains less of the
    residual and ends *unknown* below ``fit_threshold`` — never an impossible
    magnitude. While isolating, the live magnitudes are clipped into the set.

    ``parsimony`` ≥ 0 (with a noise estimate): one fault is named for one. Of the
    stepwise fit's nested sets, the smallest whose R² reaches ``fit_threshold`` and comes
    within ``parsimony`` of the whole fit's is the verdict: a further pattern must explain
    that much more of the residual to be named (0: every pattern the stepwise test
    admits, the rule before drake_fdi 0.4).
    """
    m = len(s_e)
    upper = np.full(m, np.inf) if upper is None else np.asarray(upper, dtype=float)
    sigma = correlations_from_sums(n, s_r, s_rr, s_e, np.diag(gram), s_re)
    none = np.zeros(m, bool)
    if n < 2 or s_rr <= 0:
        status = Status.UNKNOWN if final else Status.ISOLATING
        return Decision(sigma, none, np.zeros(m), status, np.zeros(m), 0.0)
    if not final:  # the paper's rule, live; the fit only at the end of the horizon
        isolated = sigma > correlation_threshold
        magnitude = np.clip(_magnitudes(isolated, s_r, s_e, s_re, gram, single), 0.0, upper)
        return Decision(sigma, isolated, magnitude, Status.ISOLATING, np.zeros(m), 0.0)
    noise = max(float(noise), 0.0)
    if noise > 0.0:
        path = _forward_selection(gram, s_re, s_rr, noise, upper)
        best_fit, ssr = path[-1]
        nu = min(noise, ssr / n)
        above = s_rr - n * nu
        r2 = 1.0 - (ssr - n * nu) / above if above > 0 else 0.0
        if parsimony > 0 and above > 0:
            for k_fit, ssr_k in path[1:]:
                r2_k = 1.0 - (ssr_k - n * nu) / above
                if r2_k >= fit_threshold and r2_k >= r2 - parsimony:
                    best_fit, r2 = k_fit, r2_k
                    break
    else:
        best_fit, r2 = nonnegative_fit_from_sums(gram, s_re, s_rr, upper)
        above = s_rr
    share = (
        best_fit * np.sqrt(np.maximum(np.diag(gram), 0.0)) / math.sqrt(above)
        if above > 0
        else np.zeros(m)
    )
    isolated = (share >= significance) & (best_fit > 0) if r2 >= fit_threshold else none
    status = Status.ISOLATED if isolated.any() else Status.UNKNOWN
    # The final magnitudes are the least squares (25) over the isolated set, for one
    # pattern too: (24)'s ratio of sums carries the whole noise of the increments in its
    # numerator (on a good-encoder run it gave K = -0.057 for a 5 % loss that least
    # squares put at 0.050); noise-free, the two agree.
    magnitude = least_squares_from_sums(gram, s_re, isolated, upper)
    return Decision(sigma, isolated, magnitude, status, best_fit, r2)


def _magnitudes(isolated, s_r, s_e, s_re, gram, single) -> np.ndarray:
    """The isolated patterns' magnitudes: (24) for one (``single="ratio"``), else (25)."""
    if isolated.sum() == 1 and single == "ratio":
        j = int(np.flatnonzero(isolated)[0])
        magnitude = np.zeros(len(s_e))
        magnitude[j] = s_r / s_e[j] if s_e[j] != 0 else 0.0  # eq. (24)
        return magnitude
    return least_squares_from_sums(gram, s_re, isolated)  # eq. (25)


def update_running_mean(acc, value: float, lam: float) -> None:
    """One step of the exponentially weighted mean kept as ``acc`` = [Σ λ^k v, Σ λ^k]
    (in place; ``noise_level`` computes the same over a whole array)."""
    acc[0] = lam * acc[0] + (1.0 - lam) * value
    acc[1] = lam * acc[1] + (1.0 - lam)


def running_mean(acc) -> float:
    """The mean kept by :func:`update_running_mean` (0 before any value)."""
    return float(acc[0] / acc[1]) if acc[1] > 0 else 0.0


def noise_level(increments, *, sample_period: float, window: float) -> float:
    """The running mean of Δr² with time constant ``window`` at the last of
    ``increments`` (one per ``sample_period``; NaN skipped), as FaultIsolator keeps it
    before the detection: Σ λ^{N−1−k} Δr_k² / Σ λ^{N−1−k}, λ = exp(−h/τ); 0 for no data
    or ``window`` 0."""
    d = np.asarray(increments, dtype=float)
    d = d[np.isfinite(d)]
    if window <= 0 or not len(d):
        return 0.0
    weights = np.exp(-sample_period / window * np.arange(len(d))[::-1])
    return float(weights @ (d * d) / weights.sum())


def num_sums(m: int) -> int:
    """Length of the flat vector [n, Σr, Σr², Σe (m), Σre (m), Σeeᵀ (m²)]."""
    return 3 + 2 * m + m * m


def accumulate(sums: np.ndarray, r: float, e: np.ndarray) -> None:
    """Adds one sample (r, e) to the flat sums vector, in place."""
    m = len(e)
    sums[0] += 1.0
    sums[1] += r
    sums[2] += r * r
    sums[3 : 3 + m] += e
    sums[3 + m : 3 + 2 * m] += r * e
    sums[3 + 2 * m :] += np.outer(e, e).ravel()


def accumulate_block(sums: np.ndarray, r: np.ndarray, e: np.ndarray) -> None:
    """Adds n observations at once, r (n,) against e (n, m), to the flat sums, in place
    (the momentum observer: one observation per joint)."""
    m = e.shape[1]
    sums[0] += len(r)
    sums[1] += r.sum()
    sums[2] += r @ r
    sums[3 : 3 + m] += e.sum(axis=0)
    sums[3 + m : 3 + 2 * m] += e.T @ r
    sums[3 + 2 * m :] += (e.T @ e).ravel()


def unpack(sums: np.ndarray, m: int):
    """(n, Σr, Σr², Σe, Σre, Σeeᵀ) from the flat sums vector."""
    return (
        sums[0],
        sums[1],
        sums[2],
        sums[3 : 3 + m],
        sums[3 + m : 3 + 2 * m],
        sums[3 + 2 * m :].reshape(m, m),
    )


def sample_times(t_end, *, t_f, horizon, sample_period) -> np.ndarray:
    """The isolator's sampling instants in (t_F, t_F + horizon], up to ``t_end``: the
    multiples of ``sample_period`` (its periodic event)."""
    first = math.floor(t_f / sample_period) + 1
    last = math.floor((t_f + horizon) / sample_period + 1e-9)
    ts = sample_period * np.arange(first, last + 1)
    return ts[ts <= t_end + 1e-12]


def sample_signals(
    t, fault_energy, pattern_energies, *, t_f, horizon, sample_period, comparison="increments"
):
    """Offline: the samples the isolator compares, from logs (linear interpolation).

    Returns (r (N,), e (N, m)) over the sampling instants in (t_F, t_F + horizon] —
    the same samples the block takes.
    """
    t = np.asarray(t, dtype=float)
    ts = sample_times(t[-1], t_f=t_f, horizon=horizon, sample_period=sample_period)
    w = np.interp(np.concatenate([[t_f], ts]), t, fault_energy)
    e = np.stack(
        [
            np.interp(np.concatenate([[t_f], ts]), t, pattern_energies[:, j])
            for j in range(pattern_energies.shape[1])
        ],
        axis=1,
    )
    if comparison == "increments":
        return np.diff(w), np.diff(e, axis=0)
    return w[1:] - w[0], e[1:] - e[0]


def sums_of(r, e):
    """The streaming sums of samples r (N,), e (N, m): (n, Σr, Σr², Σe, Σre, Σeeᵀ)."""
    return len(r), r.sum(), r @ r, e.sum(axis=0), e.T @ r, e.T @ e
