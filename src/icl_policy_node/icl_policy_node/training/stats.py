"""Statistics of the experiments: Wilson intervals, SPL, seed bands of curves and the verdict rule.

The one place these are computed: ``icl evaluate`` (SPL), the experiment suites (intervals, bands)
and ``docs/results.md`` (verdicts) all use this module.
"""
from __future__ import annotations

import math
from typing import Sequence

import numpy as np

#: z of a two-sided 95 % interval.
Z95 = 1.959963984540054
HOLDS, DOES_NOT_HOLD, INCONCLUSIVE = "holds", "does not hold", "inconclusive at this budget"

#: The rules behind :func:`compare_verdict` and :func:`threshold_verdict`, as docs/results.md states them.
VERDICT_RULES = (
    "A comparison \"A is better than B\" **holds** when the 95 % Wilson intervals of A and B (all seeds' "
    "evaluation episodes pooled) are disjoint with A above, and A's success is above B's in every seed; it "
    "**does not hold** when B's interval lies above A's, or when the intervals overlap and A's pooled success "
    "is not above B's; otherwise it is **inconclusive at this budget**. An absolute claim (\"the agent learns "
    "the task\") holds when the interval's lower bound is at least the threshold named with it, does not hold "
    "when its upper bound is below it, and is inconclusive otherwise. Pooling the episodes of all seeds "
    "ignores the spread between seeds; the every-seed condition and the per-seed values in each table are "
    "there for that. A speed claim (\"A learns faster than B\") is judged on the episodes each seed played "
    "until its stage passed: it holds when every seed of A needed fewer than every seed of B, does not hold "
    "when A's mean is not below B's, and is inconclusive otherwise (a stage that never passed counts its "
    "whole budget).")


def wilson_interval(successes: int, n: int, z: float = Z95) -> tuple[float, float]:
    """The Wilson score interval of a success rate (``successes`` of ``n``); (0, 1) for n = 0."""
    if n <= 0:
        return 0.0, 1.0
    if not 0 <= successes <= n:
        raise ValueError(f"successes must be in 0..{n}, got {successes}")
    p = successes / n
    centre = (p + z * z / (2 * n)) / (1 + z * z / n)
    half = z * math.sqrt(p * (1 - p) / n + z * z / (4 * n * n)) / (1 + z * z / n)
    low = 0.0 if successes == 0 else max(0.0, centre - half)
    return low, 1.0 if successes == n else min(1.0, centre + half)


def spl_term(success: bool, optimal: int | None, length: int) -> float:
    """One episode's SPL term: S * L* / max(L*, L) (L* the oracle's length from the start, at least 1)."""
    if not success:
        return 0.0
    best = max(1, optimal) if optimal is not None else length
    return best / max(best, length)


def seed_band(curves: Sequence[tuple[np.ndarray, np.ndarray]], points: int = 200) -> tuple[np.ndarray, ...]:
    """Mean, min and max over seeds of curves ``(x, y)`` on a common grid up to the longest x.

    At each grid point only the seeds whose curve reaches it count (a stage that ended early stops
    contributing). Returns ``(grid, mean, low, high, count)``.
    """
    curves = [(np.asarray(x, float), np.asarray(y, float)) for x, y in curves if len(x)]
    if not curves:
        empty = np.zeros(0)
        return empty, empty, empty, empty, empty
    grid = np.linspace(min(x[0] for x, _ in curves), max(x[-1] for x, _ in curves), points)
    values = np.full((len(curves), points), np.nan)
    for row, (x, y) in enumerate(curves):
        inside = grid <= x[-1] + 1e-9
        values[row, inside] = np.interp(grid[inside], x, y)
    count = np.sum(~np.isnan(values), axis=0)
    with np.errstate(all="ignore"):
        return grid, np.nanmean(values, axis=0), np.nanmin(values, axis=0), np.nanmax(values, axis=0), count


def compare_verdict(a: dict, b: dict) -> str:
    """The verdict on "A is better than B" for two pooled results ({"rate", "ci", "per_seed"})."""
    if a["ci"][0] > b["ci"][1] and all(x > y for x, y in zip(a["per_seed"], b["per_seed"])):
        return HOLDS
    if b["ci"][0] > a["ci"][1] or a["rate"] <= b["rate"]:
        return DOES_NOT_HOLD
    return INCONCLUSIVE


def threshold_verdict(result: dict, threshold: float) -> str:
    """The verdict on "the success is at least ``threshold``" for a pooled result ({"ci"})."""
    low, high = result["ci"]
    if low >= threshold:
        return HOLDS
    if high < threshold:
        return DOES_NOT_HOLD
    return INCONCLUSIVE


def speed_verdict(a_episodes: Sequence[float], b_episodes: Sequence[float]) -> str:
    """The verdict on "A learns faster than B" from the episodes each seed needed (see :data:`VERDICT_RULES`)."""
    if not a_episodes or not b_episodes:
        return INCONCLUSIVE
    if max(a_episodes) < min(b_episodes):
        return HOLDS
    if np.mean(a_episodes) >= np.mean(b_episodes):
        return DOES_NOT_HOLD
    return INCONCLUSIVE
