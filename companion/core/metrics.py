"""Search metrics (the paper's Table 1), targets-found-vs-budget curves and prior-quality KL.

Definitions (``b`` = belief maps, ``H`` = total map entropy in bits):

* **Coverage %** = 100 * (cells whose belief changed, ``|b_final - b_init| > 1e-3``) / cells.
  A cell counts once however often it was seen; cells seen whose belief did not move (their
  readings cancelled out) do not count, as in the paper.
* **Entropy reduction %** = 100 * (1 - H_final / H_init), H_init the entropy of the prior.
* **Search efficiency %** = 100 * (true targets with b_final >= 0.95) / (targets present).
* **Targets found vs budget**: after each step of an episode, the budget spent so far (joules,
  seconds or primitives: any non-decreasing unit) and the targets found so far; sampled on a
  common budget grid as a step function so episodes can be averaged.
* **Symmetric KL** (Jeffreys) of two maps normalised to sum 1, and its histogram in the paper's
  five bins (0, .3], (.3, .6], (.6, .9], (.9, 1.2], (1.2, 1.5] plus an overflow bin.

Functions take one map (H, W) or a batch (N, H, W) and return a float or an (N,) array.
"""

from __future__ import annotations

import math
from typing import NamedTuple

import numpy as np
import numpy.typing as npt

FloatArray = npt.NDArray[np.float64]

COVERAGE_TOL = 1e-3
DEFAULT_FOUND_THRESHOLD = 0.95
KL_BIN_EDGES: tuple[float, ...] = (0.0, 0.3, 0.6, 0.9, 1.2, 1.5)


def _maps(x: npt.ArrayLike, name: str) -> FloatArray:
    a = np.asarray(x, dtype=np.float64)
    if a.ndim not in (2, 3):
        raise ValueError(f"{name} must be a map (H, W) or a batch (N, H, W), got shape {a.shape}")
    if not np.all(np.isfinite(a)):
        raise ValueError(f"{name} has NaN or infinite values")
    return a


def _out(x: FloatArray, ndim: int) -> FloatArray | float:
    return float(x) if ndim == 2 else x


def coverage_pct(b_init: npt.ArrayLike, b_final: npt.ArrayLike,
                 tol: float = COVERAGE_TOL) -> FloatArray | float:
    """Percentage of cells whose belief moved by more than ``tol`` between two maps."""
    b0, b1 = _maps(b_init, "b_init"), _maps(b_final, "b_final")
    if b0.shape != b1.shape:
        raise ValueError(f"b_init and b_final must have the same shape, got {b0.shape} and {b1.shape}")
    if not (math.isfinite(tol) and tol >= 0):
        raise ValueError(f"tol must be finite and >= 0, got {tol!r}")
    changed = np.abs(b1 - b0) > tol
    return _out(100.0 * changed.mean(axis=(-2, -1)), b0.ndim)


def entropy_reduction_pct(h_init: npt.ArrayLike, h_final: npt.ArrayLike) -> FloatArray | float:
    """100 * (1 - h_final / h_init) for total entropies (scalars or (N,)), h_init > 0."""
    h0 = np.asarray(h_init, dtype=np.float64)
    h1 = np.asarray(h_final, dtype=np.float64)
    if not (np.all(np.isfinite(h0)) and np.all(h0 > 0)):
        raise ValueError(f"h_init must be finite and > 0 (the prior's entropy), got {h_init!r}")
    if not (np.all(np.isfinite(h1)) and np.all(h1 >= 0)):
        raise ValueError(f"h_final must be finite and >= 0, got {h_final!r}")
    r = 100.0 * (1.0 - h1 / h0)
    return float(r) if r.ndim == 0 else r


def search_efficiency_pct(found: npt.ArrayLike, present: npt.ArrayLike) -> FloatArray | float:
    """100 * found / present (scalars or (N,)); 0 <= found <= present, present > 0."""
    f = np.asarray(found, dtype=np.float64)
    p = np.asarray(present, dtype=np.float64)
    if not (np.all(np.isfinite(p)) and np.all(p > 0)):
        raise ValueError(
            f"present must be > 0 (a world without targets has no search efficiency), got {present!r}"
        )
    if not (np.all(np.isfinite(f)) and np.all(f >= 0) and np.all(f <= p)):
        raise ValueError(f"found must be in [0, present], got found={found!r}, present={present!r}")
    r = 100.0 * f / p
    return float(r) if r.ndim == 0 else r


def targets_found(prob: npt.ArrayLike, target_mask: npt.ArrayLike,
                  threshold: float = DEFAULT_FOUND_THRESHOLD) -> FloatArray | float:
    """Number of true target cells whose belief is >= threshold (int-valued)."""
    b, t = _maps(prob, "prob"), _target_mask(target_mask, np.shape(prob))
    return _out(((b >= threshold) & t).sum(axis=(-2, -1)).astype(np.float64), b.ndim)


def false_alarms(prob: npt.ArrayLike, target_mask: npt.ArrayLike,
                 threshold: float = DEFAULT_FOUND_THRESHOLD) -> FloatArray | float:
    """Number of target-free cells whose belief is >= threshold (int-valued)."""
    b, t = _maps(prob, "prob"), _target_mask(target_mask, np.shape(prob))
    return _out(((b >= threshold) & ~t).sum(axis=(-2, -1)).astype(np.float64), b.ndim)


def _target_mask(mask: npt.ArrayLike, shape: tuple[int, ...]) -> npt.NDArray[np.bool_]:
    m = np.asarray(mask)
    if m.dtype != np.bool_:
        raise ValueError(f"target_mask must be a bool array, got dtype {m.dtype}")
    if m.shape != tuple(shape[-2:]) and m.shape != tuple(shape):
        raise ValueError(f"target_mask shape {m.shape} does not match the belief maps {tuple(shape)}")
    return m


class EpisodeMetrics(NamedTuple):
    """The paper's three metrics for one episode, plus the counts behind them."""

    coverage_pct: float
    entropy_reduction_pct: float
    search_efficiency_pct: float
    found: int
    present: int
    false_alarms: int


def episode_metrics(prior_prob: npt.ArrayLike, final_prob: npt.ArrayLike, target_mask: npt.ArrayLike,
                    threshold: float = DEFAULT_FOUND_THRESHOLD) -> EpisodeMetrics:
    """All metrics of one episode from its prior and final belief (H, W) and the true targets."""
    from companion.core.belief import entropy_bits

    b0, b1 = _maps(prior_prob, "prior_prob"), _maps(final_prob, "final_prob")
    if b0.ndim != 2:
        raise ValueError(f"episode_metrics takes one map (H, W), got {b0.shape}")
    t = _target_mask(target_mask, b0.shape)
    present = int(t.sum())
    found = int(targets_found(b1, t, threshold))
    return EpisodeMetrics(
        float(coverage_pct(b0, b1)), float(entropy_reduction_pct(entropy_bits(b0), entropy_bits(b1))),
        float(search_efficiency_pct(found, present)), found, present, int(false_alarms(b1, t, threshold)),
    )


def found_vs_budget(spent: npt.ArrayLike, found: npt.ArrayLike, budget_grid: npt.ArrayLike) -> FloatArray:
    """Targets found as a step function of budget spent, sampled at ``budget_grid`` (M,).

    Args:
        spent: (T,) budget spent after each step, finite, >= 0, non-decreasing.
        found: (T,) targets found after each step.
        budget_grid: (M,) budgets to sample at, finite.
    Returns:
        (M,) the ``found`` of the last step with spent <= b, 0 before the first step.
    """
    s = np.asarray(spent, dtype=np.float64)
    f = np.asarray(found, dtype=np.float64)
    g = np.asarray(budget_grid, dtype=np.float64)
    if s.ndim != 1 or f.shape != s.shape:
        raise ValueError(
            f"spent and found must be 1-D arrays of the same length, got {s.shape} and {f.shape}"
        )
    if not (np.all(np.isfinite(s)) and np.all(s >= 0) and np.all(np.diff(s) >= 0)):
        raise ValueError("spent must be finite, >= 0 and non-decreasing")
    if not (np.all(np.isfinite(f)) and np.all(f >= 0)):
        raise ValueError("found must be finite and >= 0")
    if g.ndim != 1 or not np.all(np.isfinite(g)):
        raise ValueError(f"budget_grid must be a finite 1-D array, got shape {g.shape}")
    k = np.searchsorted(s, g, side="right") - 1
    if f.size == 0:
        return np.zeros(g.shape)
    return np.where(k >= 0, f[np.clip(k, 0, None)], 0.0)


def found_curve_area(curve: npt.ArrayLike, budget_grid: npt.ArrayLike, present: float) -> float:
    """Normalised area under a found-vs-budget curve, in [0, 1]: 1 = every target found at once."""
    c = np.asarray(curve, dtype=np.float64)
    g = np.asarray(budget_grid, dtype=np.float64)
    if c.shape != g.shape or g.ndim != 1 or g.size < 2 or np.any(np.diff(g) <= 0):
        raise ValueError("curve and budget_grid must be 1-D, same length >= 2, budget_grid increasing")
    if not present > 0:
        raise ValueError(f"present must be > 0, got {present!r}")
    return float(np.trapezoid(c, g) / (present * (g[-1] - g[0])))


def symmetric_kl(p: npt.ArrayLike, q: npt.ArrayLike) -> FloatArray | float:
    """Symmetric (Jeffreys) KL divergence in nats of two maps, each normalised to sum 1 first:
    ``sum P log(P/Q) + Q log(Q/P) = sum (P - Q) log(P/Q)`` over the last two axes.

    Inputs: (H, W) or (..., H, W), finite and >= 0 with a positive sum; a cell that is zero in
    exactly one map gives inf. Returns a float for one pair of maps, else an array (...).
    """
    P = _as_distribution(p, "p")
    Q = _as_distribution(q, "q")
    if P.shape != Q.shape:
        raise ValueError(f"symmetric_kl: p and q must have the same shape, got {P.shape} and {Q.shape}")
    with np.errstate(divide="ignore", invalid="ignore"):
        terms = (P - Q) * (np.log(P) - np.log(Q))
    terms = np.where(P == Q, 0.0, terms)
    out = terms.sum(axis=(-2, -1))
    return float(out) if P.ndim == 2 else out


def _as_distribution(x: npt.ArrayLike, name: str) -> FloatArray:
    a = np.asarray(x, dtype=np.float64)
    if a.ndim < 2:
        raise ValueError(f"symmetric_kl: {name} must be a map (H, W) or a batch (..., H, W), got {a.shape}")
    if not np.all(np.isfinite(a)) or np.any(a < 0):
        raise ValueError(f"symmetric_kl: {name} must be finite and >= 0 everywhere")
    total = a.sum(axis=(-2, -1), keepdims=True)
    if np.any(total <= 0):
        raise ValueError(f"symmetric_kl: {name} must have a positive sum")
    return a / total


class KLHistogram(NamedTuple):
    """Counts of KL values in the paper's bins: counts[k] is (edges[k], edges[k+1]] (the first
    bin also holds 0); overflow counts values above edges[-1]."""

    edges: tuple[float, ...]
    counts: tuple[int, ...]
    overflow: int

    def format(self, width: int = 40) -> str:
        """Text histogram, one line per bin, bars scaled to ``width`` characters."""
        labels = [f"({lo:.1f}, {hi:.1f}]" for lo, hi in zip(self.edges[:-1], self.edges[1:], strict=True)]
        labels.append(f"> {self.edges[-1]:.1f}")
        counts = [*self.counts, self.overflow]
        top = max(max(counts), 1)
        return "\n".join(f"{lab:<12} {n:>5} {'#' * round(width * n / top)}"
                         for lab, n in zip(labels, counts, strict=True))


def kl_histogram(kls: npt.ArrayLike, edges: tuple[float, ...] = KL_BIN_EDGES) -> KLHistogram:
    """Bin KL values (finite, >= 0) into right-closed bins; see KLHistogram."""
    k = np.asarray(kls, dtype=np.float64).ravel()
    if not np.all(np.isfinite(k)) or np.any(k < 0):
        raise ValueError("kl_histogram: KL values must be finite and >= 0")
    e = np.asarray(edges, dtype=np.float64)
    if e.ndim != 1 or e.size < 2 or e[0] != 0 or np.any(np.diff(e) <= 0):
        raise ValueError(f"kl_histogram: edges must start at 0 and increase, got {edges!r}")
    idx = np.clip(np.searchsorted(e, k, side="left") - 1, 0, None)
    counts = np.bincount(idx[k <= e[-1]], minlength=e.size - 1)
    return KLHistogram(tuple(float(v) for v in e), tuple(int(v) for v in counts), int(np.sum(k > e[-1])))




class KLSummary(NamedTuple):
    """Mean, standard deviation, minimum and maximum of a set of KL values, and their count."""

    n: int
    mean: float
    std: float
    min: float
    max: float


def kl_summary(kls: npt.ArrayLike) -> KLSummary:
    """Summary statistics of KL values (at least one, finite)."""
    k = np.asarray(kls, dtype=np.float64).ravel()
    if k.size == 0 or not np.all(np.isfinite(k)):
        raise ValueError("kl_summary needs at least one finite KL value")
    return KLSummary(int(k.size), float(k.mean()), float(k.std()), float(k.min()), float(k.max()))
