"""Small statistics helpers shared by the evaluation tools: the Wilson interval of one success rate
(``lpaf-sweep``, ``lpaf-reproduce``) and the bootstrap over layouts of a mean success over cells, of a paired
difference and of their across-training-seed mean (``lpaf-combine``). numpy only."""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike

# Two-sided 95% normal quantile, Phi^-1(0.975).
Z_95 = 1.959963984540054


def wilson_interval(successes: int, n: int, z: float = Z_95) -> tuple[float, float]:
    """Wilson score interval for a binomial proportion.

    Args:
        successes: number of successful episodes, 0 <= successes <= n.
        n: number of episodes.
        z: normal quantile of the interval (1.96 for 95%).

    Returns:
        (low, high) bounds of the interval in [0, 1]. For n == 0 the uninformative interval (0, 1).
    """
    if n < 0 or successes < 0 or successes > n:
        raise ValueError(f"expected 0 <= successes <= n, found successes={successes}, n={n}")
    if n == 0:
        return 0.0, 1.0
    p = successes / n
    z2 = z * z
    denom = 1.0 + z2 / n
    centre = (p + z2 / (2 * n)) / denom
    half = z * math.sqrt(p * (1.0 - p) / n + z2 / (4 * n * n)) / denom
    # Clamp rounding noise so that 0/n gives exactly 0 and n/n exactly 1.
    low = 0.0 if successes == 0 else max(0.0, centre - half)
    high = 1.0 if successes == n else min(1.0, centre + half)
    return low, high


# ----------------------------------------------------------------------------------------------------------
# Bootstrap over layouts
# ----------------------------------------------------------------------------------------------------------

DEFAULT_RESAMPLES = 2000


@dataclass(frozen=True)
class Interval:
    """A point estimate and its bootstrap percentile interval (``level`` two-sided, e.g. 95%)."""

    mean: float
    low: float
    high: float


def layout_scores(successes: ArrayLike) -> np.ndarray:
    """Per-layout success averaged over the cells.

    Args:
        successes: per-episode outcomes (bool or 0/1), shape ``(n_layouts,)`` for a single cell or
            ``(n_cells, n_layouts)``; column ``j`` is the same layout (episode seed) in every cell.

    Returns:
        float array ``(n_layouts,)``: column means. Their mean is the mean success over the cells.

    Raises:
        ValueError: an empty array or one with more than two dimensions.
    """
    a = np.asarray(successes, dtype=float)
    if a.ndim == 1:
        a = a[None, :]
    if a.ndim != 2 or a.shape[0] == 0 or a.shape[1] == 0:
        raise ValueError(f"expected successes of shape (n_layouts,) or (n_cells, n_layouts), found {a.shape}")
    return a.mean(axis=0)


def seeds_layout_bootstrap(
    per_seed: Sequence[ArrayLike],
    baseline: Sequence[ArrayLike] | None = None,
    n_resamples: int = DEFAULT_RESAMPLES,
    rng_seed: int = 0,
    level: float = 0.95,
    shared_layouts: bool = False,
) -> Interval:
    """Layout bootstrap of the mean success over cells, averaged over training seeds (or of a paired difference).

    Scheme. Training seed ``i`` was evaluated on a set of ``L_i`` layouts (episode seeds), each layout in every
    cell (azimuth): ``per_seed[i]`` has shape ``(n_cells, L_i)``. The statistic is the across-seed mean of each
    seed's mean over its cells and layouts (every seed weighs the same). One bootstrap replicate draws layouts
    with replacement, keeps the drawn columns in every cell (layouts are shared across cells, so a layout that
    is hard everywhere stays hard everywhere) and recomputes the statistic; the interval is the ``level``
    percentile interval of ``n_resamples`` replicates. How the layouts are drawn:

    - ``shared_layouts=False`` (each seed evaluated on its own layouts): within each training seed
      independently, ``L_i`` of its layouts;
    - ``shared_layouts=True`` (every seed evaluated on the same layouts, column ``j`` the same layout in every
      seed's array, e.g. ``lpaf-reproduce --eval-seed``): one draw of ``L`` layout indices per replicate, used
      for every seed, so that a layout hard for every seed weighs on every seed at once (independent draws
      would average that shared layout luck away and give too narrow an interval when the seeds agree on
      which layouts are hard).

    With ``baseline`` (same shapes, same layouts per seed as ``per_seed``) the statistic is the difference
    ``per_seed - baseline`` and both sides use the same drawn layouts (a paired bootstrap).

    The interval is the evaluation noise of these trained policies: the training seeds are fixed, not
    resampled (with two or three of them a resample of seeds says little); report their spread beside it.

    Args:
        per_seed: one ``(n_cells, L_i)`` or ``(L_i,)`` outcome array (bool or 0/1) per training seed.
        baseline: optional, the same for the policy subtracted.
        n_resamples: bootstrap replicates.
        rng_seed: seed of the numpy generator; the same inputs and seed give the same interval, and inputs of
            the same shapes get the same drawn layouts (one seed: both schemes draw the same).
        level: two-sided coverage of the percentile interval.
        shared_layouts: draw one layout resample shared by every seed (their arrays must have the same number
            of layouts, in the same order) rather than one per seed.

    Returns:
        :class:`Interval` with the statistic on the data and the percentile bounds.

    Raises:
        ValueError: no seed, a baseline whose seeds or shapes differ, shared layouts of unequal counts, a bad
            ``n_resamples`` or ``level``.
    """
    if not per_seed:
        raise ValueError("expected at least one training seed's outcomes, found none")
    if n_resamples < 1 or not 0.0 < level < 1.0:
        raise ValueError(f"expected n_resamples >= 1 and 0 < level < 1, found {n_resamples}, {level}")
    scores = [layout_scores(s) for s in per_seed]
    if baseline is not None:
        if len(baseline) != len(per_seed):
            raise ValueError(f"expected a baseline per seed ({len(per_seed)}), found {len(baseline)}")
        shapes = [(np.shape(a), np.shape(b)) for a, b in zip(per_seed, baseline, strict=True)]
        if any(a != b for a, b in shapes):
            raise ValueError(f"expected the same (cells, layouts) shapes as the baseline, found {shapes}")
        scores = [s - layout_scores(b) for s, b in zip(scores, baseline, strict=True)]
    rng = np.random.default_rng(rng_seed)
    if shared_layouts:
        sizes = {s.size for s in scores}
        if len(sizes) != 1:
            raise ValueError(
                f"expected the same layouts for every seed (shared), found counts {sorted(sizes)}"
            )
        # Averaging over seeds commutes with drawing the same columns: resample the across-seed layout means.
        drawn = rng.integers(0, scores[0].size, size=(n_resamples, scores[0].size))
        replicates = np.mean(scores, axis=0)[drawn].mean(axis=1)
    else:
        replicates = np.zeros(n_resamples)
        for s in scores:
            drawn = rng.integers(0, s.size, size=(n_resamples, s.size))
            replicates += s[drawn].mean(axis=1)
        replicates /= len(scores)
    alpha = (1.0 - level) / 2.0
    low, high = np.quantile(replicates, [alpha, 1.0 - alpha])
    return Interval(float(np.mean([s.mean() for s in scores])), float(low), float(high))


def layout_bootstrap(
    successes: ArrayLike, n_resamples: int = DEFAULT_RESAMPLES, rng_seed: int = 0, level: float = 0.95
) -> Interval:
    """One training seed: the mean success over cells and its layout-bootstrap interval.

    ``successes`` has shape ``(n_cells, n_layouts)`` (or ``(n_layouts,)``), column ``j`` the same layout in every
    cell; each replicate resamples the layouts (columns) with replacement, the same ones in every cell. See
    :func:`seeds_layout_bootstrap` for the arguments."""
    return seeds_layout_bootstrap([successes], None, n_resamples, rng_seed, level)


def paired_layout_bootstrap(
    successes: ArrayLike,
    baseline: ArrayLike,
    n_resamples: int = DEFAULT_RESAMPLES,
    rng_seed: int = 0,
    level: float = 0.95,
) -> Interval:
    """One training seed: mean success of ``successes`` minus that of ``baseline`` (same cells, same layouts),
    with the interval of a paired layout bootstrap (the same resampled layouts for both policies)."""
    return seeds_layout_bootstrap([successes], [baseline], n_resamples, rng_seed, level)
