"""Fixed-lag marginalization of old keyframes, keeping the object pose O alive.

O is linked to every keyframe, so each iSAM2 update re-sums the cached factors on O from the whole
Bayes tree and its cost grows with the graph. Folding the oldest keyframes into a linear marginal on the
variables they touch (O and the next keyframe) keeps the graph, and the per-keyframe cost, bounded.
"""

from __future__ import annotations

from collections.abc import Iterable

import gtsam


def marginalize(
    factors: dict[int, gtsam.NonlinearFactor], values: gtsam.Values, old_keys: Iterable[int], next_slot: int
) -> tuple[dict[int, gtsam.NonlinearFactor], gtsam.Values, int]:
    """Eliminate ``old_keys`` at ``values`` from the factors (by slot).

    Returns the factors that remain (untouched ones plus ``LinearContainerFactor`` marginals, which keep
    their linearization point), the values without the old keys, and the next free slot.
    """
    old = set(old_keys)
    kept: dict[int, gtsam.NonlinearFactor] = {}
    linear = gtsam.GaussianFactorGraph()
    for slot, factor in factors.items():
        if any(k in old for k in factor.keys()):
            linear.push_back(factor.linearize(values))
        else:
            kept[slot] = factor
    _, marginal = linear.eliminatePartialMultifrontal(sorted(old))
    for i in range(marginal.size()):
        factor = marginal.at(i)
        if factor is not None and len(factor.keys()) > 0:
            kept[next_slot] = gtsam.LinearContainerFactor(factor, values)
            next_slot += 1
    remaining = gtsam.Values()
    for key in values.keys():
        if key not in old:
            try:
                remaining.insert(key, values.atPose3(key))
            except RuntimeError:   # a vector variable (a camera's latency)
                remaining.insert(key, values.atVector(key))
    return kept, remaining, next_slot
