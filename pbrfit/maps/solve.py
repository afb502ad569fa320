"""The per-pixel solver of the maps: a batch of small least-squares problems in one program.

Each pixel is its own problem: ``3 V`` residuals (its value in each of the ``V`` images) and
the workflow's few parameters. Thousands of them are solved side by side (vmapped): the
profile start of :mod:`pbrfit.fitting.start` and the uniform fit's values (the better end
kept; two ends the noise cannot tell apart widen the standard errors), each a fixed number of projected
Levenberg-Marquardt steps (normal equations of a ``P x P`` system; parameters pushed against
their bounds by the gradient held there), then the Jacobian at the solution for the standard
errors. Parameters not ``free`` stay at their starting values (the maps' fill,
:func:`pbrfit.maps.fit.fill`, fixes them). No host round trip between steps: a chunk of pixels is
one call. Units as in :mod:`pbrfit.fitting.pipeline`: each pixel's targets and shading terms
divided by its mean target.
"""

from __future__ import annotations

import functools
from typing import NamedTuple

import jax
import jax.numpy as jnp
import numpy as np

from ..fitting.objective import predict, sandwich_weights, small_inverse, spd_solve
from ..fitting.options import PARAMETRISATIONS
from ..fitting.schedule import Lanes
from ..fitting.start import profile_start
from ..shading import shading_terms

__all__ = ["LM_STEPS", "PixelSolution", "render_pixels", "solve_pixels"]

#: Levenberg-Marquardt steps per pixel and start (each a Jacobian, a P x P solve and a residual): on
#: the painted height field, 25 give the errors of 40 (medians and 90th percentiles), 15 a larger tail.
LM_STEPS = 25
#: Two starts whose ends differ in cost by less than this many times the noise variance
#: (chi-square units) are both answers: half their distance is added to the standard error.
AMBIGUOUS_CHI2 = 4.0


class PixelSolution(NamedTuple):
    """Per pixel: ``p`` ``(B, P)``, ``cost`` (sum of squared residuals, in the pixel's
    units), ``n_res`` (residuals that count), ``cov`` ``(B, P, P)`` (the parameters'
    covariance: the sandwich of the Jacobian and the residuals, for noise that varies between
    samples; NaN for a free parameter no sample sees), ``pred`` ``(B, 3, V)`` (the render, in
    the targets' units) and ``penalty`` (Takeuchi's ``tr(H^-1 M)``: the cost the fit's own
    parameters take off, in the targets' units squared)."""

    p: np.ndarray
    cost: np.ndarray
    n_res: np.ndarray
    cov: np.ndarray
    pred: np.ndarray
    penalty: np.ndarray


def _one(target, weight, inc, p0, free, *, model, geometry, start, steps):
    par = PARAMETRISATIONS[model]
    lo, hi = jnp.asarray(par.lo, target.dtype), jnp.asarray(par.hi, target.dtype)
    unit = jnp.sum(target * weight) / jnp.maximum(3.0 * jnp.sum(weight), 1.0)
    unit = jnp.where(unit > 0, unit, 1.0)
    terms = shading_terms(inc)
    terms = terms.in_units(unit)
    y = target / unit
    p0 = jnp.clip(p0, lo, hi)

    def res(p):
        return (weight * (predict(p, terms, model, geometry) - y)).reshape(-1)

    def cost_of(p):
        r = res(p)
        return r @ r

    def step(_, state):
        p, lam, cost = state
        r = res(p)
        jac = jax.jacfwd(res)(p)
        g = jac.T @ r
        pinned = ((p <= lo) & (g > 0)) | ((p >= hi) & (g < 0)) | ~free
        move = (~pinned).astype(target.dtype)
        h = (jac.T @ jac) * move[:, None] * move[None, :]
        a = h + lam * jnp.diag(jnp.diag(h) + 1e-12) + jnp.diag(1.0 - move) + 1e-12 * jnp.eye(len(p))
        q = jnp.clip(p - move * spd_solve(a, move * g), lo, hi)
        c = cost_of(q)
        better = jnp.isfinite(c) & (c < cost)
        return (jnp.where(better, q, p), jnp.where(better, lam * 0.3, jnp.minimum(lam * 10.0, 1e8)),
                jnp.where(better, c, cost))

    def solve_from(q):
        return jax.lax.fori_loop(0, steps, step, (q, jnp.asarray(1e-3, target.dtype), cost_of(q)))

    p, _, cost = solve_from(p0)
    other = p
    if start:     # and from the profile start: the lower cost of the two (a pixel has few samples)
        q = jnp.clip(jnp.where(free, profile_start(y, weight, terms, model, geometry, "none"), p0), lo, hi)
        q, _, c = solve_from(q)
        other = jnp.where(c < cost, p, q)
        # two ends the noise cannot tell apart: both answers are the data's
        sigma2 = jnp.minimum(c, cost) / jnp.maximum(3.0 * jnp.sum(weight) - jnp.sum(free), 1.0)
        other = jnp.where(jnp.abs(c - cost) < AMBIGUOUS_CHI2 * sigma2, other, jnp.where(c < cost, q, p))
        p, cost = jnp.where(c < cost, q, p), jnp.minimum(c, cost)
    r = res(p)
    jac = jax.jacfwd(res)(p) * free
    n_res = 3.0 * jnp.sum(weight)
    inv = small_inverse(jac.T @ jac)
    # the sandwich (HC3): noise whose variance changes from sample to sample (a camera's grows
    # with the signal, a highlight's is the largest) is weighted as it is, not pooled, and a
    # sample that alone decides a parameter (the one highlight of a sharp lobe) by its leverage
    root = jnp.sqrt(sandwich_weights(r, jnp.einsum("ip,pq,iq->i", jac, inv, jac)))[:, None] * jac
    meat = root.T @ root
    # the sandwich as A A^T (A = H^-1 J^T W^1/2): never a negative variance. inv @ meat @ inv in
    # float32 cancelled to negative ones where two parameters trade off (albedo and metallic of a
    # near-white pixel: J^T J's smallest eigenvalue 1e-8 of its largest), which read as 0
    half = inv @ root.T
    cov = (half @ half.T + jnp.diag(jnp.square(p - other) / 4.0)) * free[:, None] * free[None, :]
    # a free parameter the images do not see (every sample clipped): its variance is unknown
    cov = jnp.where(jnp.diag(free & (jnp.diagonal(jac.T @ jac) <= 0)), jnp.nan, cov)
    # Takeuchi's penalty tr(H^-1 M): what a fit's own parameters take off its cost on average
    # (P noise variances for equal noise; more where the noisiest samples decide the fit), at
    # most 4 P noise variances: where one sample decides a parameter, HC3's leverage and an
    # ill-conditioned inverse blow it up (gold letters then took a plastic's material)
    n_free = jnp.sum(free)
    penalty = jnp.minimum(jnp.trace(inv @ meat), 4.0 * n_free * cost / jnp.maximum(n_res - n_free, 1.0)) * unit * unit
    return p, cost, n_res, cov, predict(p, terms, model, geometry) * unit, penalty


@functools.partial(jax.jit, static_argnames=("model", "geometry", "start", "steps"))
def _chunk(target, weight, inc, p0, free, *, model, geometry, start, steps):
    return jax.vmap(functools.partial(_one, model=model, geometry=geometry, start=start, steps=steps))(
        target, weight, inc, p0, free)


def _in_chunks(program, n: int, chunk: int, devices, *args, **static):
    """``program`` over the ``n`` rows of ``args`` (host arrays, rows first), ``chunk`` rows a
    call (fewer rows: a multiple of 256, so that a new object rarely compiles; the last chunk
    padded with repeats), each call's rows split over ``devices`` (all of JAX's by default) as
    one SPMD program (:class:`pbrfit.fitting.schedule.Lanes`); the outputs as host arrays."""
    lanes = Lanes.over(list(jax.devices() if devices is None else devices))
    d = 1 if lanes.sharding is None else len(lanes.sharding.mesh.devices.flat)
    size = -(-min(chunk, -(-n // 256) * 256) // d) * d
    outs = []
    for first in range(0, n, size):
        idx = np.minimum(np.arange(first, first + size), n - 1)
        part = lanes.put(jax.tree_util.tree_map(lambda x: np.asarray(x)[idx], args))
        outs.append([x[:n - first] for x in jax.tree_util.tree_leaves(lanes.get(program(*part, **static)))])
    return [np.concatenate(x) for x in zip(*outs)]


def solve_pixels(target, weight, inc, p0, free, *, model: str, geometry: str, start: bool = True,
                 steps: int = LM_STEPS, chunk: int = 2048, devices=None) -> PixelSolution:
    """Solve every pixel: ``target`` ``(B, 3, V)`` linear radiance, ``weight`` ``(B, V)`` 0/1,
    ``inc`` an :class:`~pbrfit.geometry.Incidence` of ``(B, V, L)``, ``p0`` ``(B, P)`` the
    values of parameters not ``free`` (``(B, P)`` bool; with ``start``, the free ones start
    from the profile start, else from ``p0``), ``chunk`` pixels a call, over ``devices``."""
    return PixelSolution(*_in_chunks(_chunk, len(target), chunk, devices, target, weight, inc, p0, free,
                                     model=model, geometry=geometry, start=start, steps=steps))


@functools.partial(jax.jit, static_argnames=("model", "geometry"))
def _render_chunk(p, inc, *, model, geometry):
    return jax.vmap(lambda q, i: predict(q, shading_terms(i), model, geometry))(p, inc)


def render_pixels(p, inc, *, model: str, geometry: str = "schlick-ggx", chunk: int = 8192,
                  devices=None) -> np.ndarray:
    """The render ``(B, 3, V)`` of per-pixel parameters ``p`` ``(B, P)`` under an
    :class:`~pbrfit.geometry.Incidence` of ``(B, V, L)``: the solver's own model, pixel by pixel."""
    return _in_chunks(_render_chunk, len(p), chunk, devices, p, inc, model=model, geometry=geometry)[0]
