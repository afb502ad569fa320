"""Robust losses by iteratively reweighted least squares (IRLS) around the bounded solve.

Residuals are standardised by their median absolute deviation (``1.4826 * median``, the
standard deviation under Gaussian noise), mapped to Huber or Cauchy weights, and the bounded
solve is run again with them, until no parameter moves by more than :data:`MOVED`.

The standard errors of a robust fit are the M-estimator's sandwich, whose bread is the loss's
Hessian, not the weighted ``J^T J`` the last solve saw (:func:`robust_bend`): a Huber pixel
beyond the threshold moves the loss by a constant along its residual, so only its component
across the residual counts. Taken as ``sum w J^T J``, the errors were 1.5-2 times too small
under noise that grows with the signal (a fifth of the pixels, the highlight's, past the threshold).
"""

from __future__ import annotations

import numpy as np

from .schedule import in_lanes, scaled_residuals_batch, solve_bounded

__all__ = ["MOVED", "ROBUST_C", "irls", "robust_bend", "robust_weights"]

#: Tuning constants of the robust losses (95% efficiency under Gaussian noise).
ROBUST_C = {"huber": 1.345, "cauchy": 2.385}
#: A fit whose parameters move by less than this in a reweighting is done.
MOVED = 1e-4


def robust_weights(u, loss):
    """IRLS weights of standardised residuals ``u`` for the Huber or Cauchy loss."""
    c = ROBUST_C[loss]
    if loss == "huber":
        return np.where(u <= c, 1.0, c / np.maximum(u, 1e-12))
    return 1.0 / (1.0 + (u / c) ** 2)


def robust_bend(u, loss):
    """How much of each sample's weighted ``J^T J`` along its residual the loss's Hessian lacks:
    ``1 - psi'(u) / w(u)`` of standardised residuals ``u`` (``psi`` the loss's influence, ``w =
    psi / u`` its IRLS weight). The Hessian of ``rho(|r| / sigma)`` in a sample's residual
    vector ``r`` is ``w (I - rr^T/|r|^2) + psi' rr^T/|r|^2`` (over ``sigma^2``), so its bread is
    ``sum_i J_i^T w_i (I - a_i rr^T/|r|^2) J_i`` with ``a_i`` this. Huber: 0 within the threshold,
    1 beyond it (``psi' = 0``); Cauchy: ``min(2 t^2 / (1 + t^2), 1)``, ``t = u / c`` (its ``psi'``,
    negative beyond ``c``, taken as 0, so that the bread stays positive definite)."""
    c = ROBUST_C[loss]
    if loss == "huber":
        return (u > c).astype(float)
    t2 = (u / c) ** 2
    return np.minimum(2 * t2 / (1 + t2), 1.0)


def irls(solved, target, valid, terms, *, loss, irls_steps, lanes, opts, tol, held=None, pinned=None):
    """Reweight and solve again, at most ``irls_steps`` times, from ``solved`` (the bounded
    solve's ``(p, cost, result, steps)`` with 0/1 weights per channel ``valid`` ``(B, 3, N)``,
    laid out as ``target``; each pixel weighted by the RMS of its channels fitted), ``held`` its parameters on
    their bounds), each fit of the batch until it stops moving. Each solve starts from the last
    one's active set: a metal's metallic, clipped onto its bound, took a round of its own to be
    held again in every solve (96 images under Huber weights: four solver calls -> three);
    ``pinned`` the user's holds (:func:`~pbrfit.fitting.schedule.solve_bounded`).
    Returns ``(p, cost, result, steps, weight, bend)``, ``weight`` as ``valid``, ``bend`` the last
    weights' :func:`robust_bend` per pixel ``(B, N)`` (what the standard errors' bread needs)."""
    p, cost, result, steps = solved
    dt = target.dtype
    n = len(p)
    valid = np.asarray(valid)
    used = valid > 0
    channels = used.sum(1)                                                      # (B, N)
    pixel = channels > 0
    weight, bend = valid, np.zeros(pixel.shape, dt)
    done = np.zeros(n, bool)
    for _ in range(irls_steps):
        _, r = in_lanes(scaled_residuals_batch, n, lanes, p.astype(dt), target, valid, terms, **opts)
        # each pixel's RMS over its channels fitted (a clipped channel's residual is not the pixel's)
        u = np.sqrt(np.sum(np.square(np.asarray(r)) * used, 1) / np.maximum(channels, 1))     # (B, N)
        sigma = np.array([1.4826 * np.median(ui[v]) if np.any(v) else 1.0 for ui, v in zip(u, pixel)])
        sigma = np.where(sigma > 0, sigma, 1.0)
        w_new = valid * np.sqrt(robust_weights(u / sigma[:, None], loss))[:, None, :]
        weight = np.where(done[:, None, None], weight, w_new).astype(dt)
        bend = np.where(done[:, None], bend, pixel * robust_bend(u / sigma[:, None], loss)).astype(dt)
        p_new, cost_new, result_new, more, _, held_new = solve_bounded(p, target, weight, terms, lanes=lanes,
                                                                       gradients=True, fixed=held, **opts, **tol,
                                                                       pinned=pinned)
        held = held_new if held is None else np.where(done[:, None], held, held_new)
        steps = steps + np.where(done, 0, more)
        cost, result = np.where(done, cost, cost_new), np.where(done, result, result_new)
        moved = np.max(np.abs(p_new - p), -1)
        p = np.where(done[:, None], p, p_new)
        done |= moved < MOVED
        if done.all():
            break
    return p, cost, result, steps, weight, bend
