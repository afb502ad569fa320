"""Bounds by an active set: the rule that decides which parameters are held on their bounds.

A parameter the data push out of its box is fixed on the bound it crossed and the rest solved
again; a fixed one is released when its gradient pulls it back inside harder than rounding;
until the set stops changing. A change of variables such as
``p = lo + (hi - lo)(1 + sin y) / 2`` reaches the bounds too but flattens there, so the solver
halves its distance to a bound at every step, and bounds are the common case here, not the
rare one (gold's red F0 is 1, a metal's metallic is 1). The solves between rounds are
:mod:`pbrfit.fitting.schedule`'s.
"""

from __future__ import annotations

from typing import NamedTuple

import numpy as np

__all__ = ["BOUND_TOL", "RELEASE_FACTOR", "Round", "next_round"]

#: How far past a bound a solved parameter may be and still count as on it (then clipped).
BOUND_TOL = 1e-5
#: A fixed parameter is released when its gradient exceeds this many times the largest
#: gradient of the free ones (which, at their optimum, is rounding noise).
RELEASE_FACTOR = 10.0


class Round(NamedTuple):
    """The outcome of one round: the new ``fixed`` mask, the parameters clipped into the box,
    and whether the set was ``stable`` (nothing to fix or release)."""

    fixed: np.ndarray
    p: np.ndarray
    stable: bool


def next_round(p, grad, fixed, lo, hi) -> Round:
    """After a solve that held ``fixed`` at their values and ended at ``p`` with cost gradient
    ``grad`` (all ``(P,)``), the set for the next solve. A parameter outside the box by more
    than :data:`BOUND_TOL` is fixed (closer, clipping is all it takes); a fixed one on a bound
    whose gradient points into the box by more than :data:`RELEASE_FACTOR` times the free
    ones' is released (otherwise the bound is as good as the optimum, and the set would
    flip-flop)."""
    outside = ~fixed & ((p < lo - BOUND_TOL) | (p > hi + BOUND_TOL))
    noise = RELEASE_FACTOR * np.max(np.where(fixed, 0.0, np.abs(grad)))
    release = fixed & (np.abs(grad) > noise) & (((p <= lo) & (grad < 0)) | ((p >= hi) & (grad > 0)))
    stable = not (outside | release).any()
    if stable:
        return Round(fixed, p, True)
    return Round((fixed | outside) & ~release, np.clip(p, lo, hi), False)
