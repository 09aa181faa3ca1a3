"""Point estimates and confidence intervals over seeds, as RL evaluation now reports them.

The method is rliable's (Agarwal et al. 2021, "Deep Reinforcement Learning at the Edge of
the Statistical Precipice"): the interquartile mean (IQM, the mean of the middle 50 % of the
scores, ``scipy.stats.trim_mean(x, 0.25)``) and a 95 % percentile bootstrap confidence
interval over seeds. Where several tasks are aggregated, the bootstrap is stratified by
task: each task's seeds are resampled among themselves, so a task with more seeds does not
stand in for one with fewer. rliable itself is not a dependency (its ``arch < 8`` pin does
not import beside pandas 3). The resamples are drawn with numpy, which is what
``scipy.stats.bootstrap(..., method="percentile")`` computes, except that a task with a
single seed may join an aggregate.

    >>> from gym_trairl.analysis.uncertainty import interval
    >>> interval({"legs 1,3": [0.8, 0.9, 0.7], "legs 0,2": [0.6, 0.95, 0.85]})["iqm"]
    0.8125
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence

import numpy as np

#: Share cut from each end of the sorted scores: the IQM.
TRIM = 0.25
#: Bootstrap resamples (rliable's default is 2,000 too).
RESAMPLES = 2_000


def iqm(scores: Sequence[float]) -> float:
    """The interquartile mean of ``scores`` (their mean with 3 or fewer)."""
    from scipy.stats import trim_mean

    values = _finite(scores, "scores")
    return float(trim_mean(values, TRIM))


def interval(
    scores: Mapping[str, Sequence[float]] | Sequence[float],
    confidence: float = 0.95,
    resamples: int = RESAMPLES,
    seed: int = 0,
) -> dict:
    """The IQM of ``scores`` and its percentile bootstrap confidence interval over seeds.

    Args:
        scores: one task's per-seed scores, or ``{task: per-seed scores}`` to aggregate
            several tasks (their scores pooled; the bootstrap is stratified by task).
        confidence: the interval's coverage.
        resamples: bootstrap resamples.
        seed: the bootstrap's random seed (the same scores give the same interval).

    Returns:
        ``{"iqm", "ci_low", "ci_high", "confidence", "seeds", "tasks", "method"}``; with a
        single seed in every task the interval is the point itself.

    Raises:
        ValueError: for no scores, a task without scores, a non-finite score or a
            ``confidence`` outside (0, 1).
    """
    from scipy.stats import trim_mean

    if not 0.0 < confidence < 1.0:
        raise ValueError(f"confidence should lie in (0, 1), got {confidence}")
    if isinstance(scores, Mapping):
        if not scores:
            raise ValueError("expected at least one task's scores, got an empty mapping")
        tasks = {str(k): _finite(v, f"scores of {k!r}") for k, v in scores.items()}
    else:
        tasks = {"": _finite(scores, "scores")}
    samples = list(tasks.values())
    point = float(trim_mean(np.concatenate(samples), TRIM))
    out = {
        "iqm": point,
        "ci_low": point,
        "ci_high": point,
        "confidence": confidence,
        "seeds": sum(len(s) for s in samples),
        "tasks": len(samples),
        "method": "IQM, percentile bootstrap stratified by task (rliable)",
    }
    if all(len(s) < 2 for s in samples):
        return out
    rng = np.random.default_rng(seed)
    # Each task's seeds drawn with replacement among themselves, ``resamples`` times.
    draws = np.concatenate(
        [s[rng.integers(0, len(s), size=(resamples, len(s)))] for s in samples], axis=1
    )
    stats = trim_mean(draws, TRIM, axis=1)
    tail = 100 * (1 - confidence) / 2
    out["ci_low"], out["ci_high"] = (float(v) for v in np.percentile(stats, [tail, 100 - tail]))
    return out


def describe(cell: dict, digits: int = 2) -> str:
    """``"0.80 [0.70, 0.90]"``: an :func:`interval` as a table cell."""
    return f"{cell['iqm']:.{digits}f} [{cell['ci_low']:.{digits}f}, {cell['ci_high']:.{digits}f}]"


def _finite(values: Sequence[float], what: str) -> np.ndarray:
    array = np.asarray(values, dtype=float).ravel()
    if array.size == 0:
        raise ValueError(f"expected at least one score in {what}, got none")
    if not np.all(np.isfinite(array)):
        raise ValueError(f"expected finite {what}, got {array.tolist()}")
    return array
