"""Least-squares recovery of a material from an image of the sphere.

Pipeline: the pixels on the sphere (minus clipped and masked ones) -> the material-free
:class:`~pbrfit.render.ShadingTerms` of every sample, computed once -> a start from the
roughness profile (:func:`_profile_start`: for each of 24 roughness values, F0 and the
diffuse colour solved per channel in closed form -- the render is linear in them at fixed
roughness) -> the optimistix Levenberg-Marquardt solver on all samples, unbounded -> an active
set (:func:`_solve_bounded`): parameters the data push out of their box are fixed on the bound
and the rest solved again, until the set no longer changes -> standard errors from the
Gauss-Newton covariance ``sigma^2 (J^T J)^-1`` in the physical parameters.

Bounds are handled by the active set, not by a change of variables: a map such as
``p = lo + (hi - lo)(1 + sin y) / 2`` reaches the bounds but flattens there, and the solver
then halves its distance to the bound at every step (gold's red F0 is 1.0 and a metal's
metallic 1.0, so that is the common case, not the rare one).
"""

from __future__ import annotations

import concurrent.futures
import contextlib
import dataclasses
import functools
import time
from typing import Any, NamedTuple

import jax
import jax.numpy as jnp
import numpy as np

from .brdf import ALPHA_MIN, DIELECTRIC_F0, f0_from_metallic
from .errors import InputError
from .imageio import Image
from .material import MODELS, Material
from .names import LOSSES, SCALES
from .programs import kept
from .render import (check_geometry, incidence_kept, light_arrays, pixel_geometry, radiance_from_terms,
                     shading_terms, specular_bases)
from .scene import Scene

__all__ = ["LOSSES", "SCALES", "FitFailure", "FitResult", "fit", "fit_batch"]


_ROUGHNESS_MIN = float(np.sqrt(ALPHA_MIN))
#: The roughness values of the profile search, evenly spaced in log roughness.
_PROFILE_ROUGHNESS = tuple(float(r) for r in np.geomspace(_ROUGHNESS_MIN, 1.0, 24))
#: The metallic values tried when the profile's F0 and diffuse colour are mapped to albedo.
_PROFILE_METALLIC = tuple(float(m) for m in np.linspace(0.0, 1.0, 21))


class _Parametrisation(NamedTuple):
    names: tuple[str, ...]          # one per scalar parameter, in vector order
    lo: tuple[float, ...]
    hi: tuple[float, ...]


_PARAMS = {
    "metallic": _Parametrisation(
        names=("albedo_r", "albedo_g", "albedo_b", "metallic", "roughness"),
        lo=(0.0, 0.0, 0.0, 0.0, _ROUGHNESS_MIN), hi=(1.0, 1.0, 1.0, 1.0, 1.0)),
    "specular": _Parametrisation(
        names=("f0_r", "f0_g", "f0_b", "diffuse_r", "diffuse_g", "diffuse_b", "roughness"),
        lo=(0.0,) * 6 + (_ROUGHNESS_MIN,), hi=(1.0,) * 7),
}


def _shading(model: str, p):
    """Physical parameter vector -> ``(f0, diffuse, roughness)`` of the renderer."""
    if model == "metallic":
        albedo, metallic = p[:3], p[3]
        return f0_from_metallic(albedo, metallic), albedo * (1.0 - metallic), p[4]
    return p[:3], p[3:6], p[6]


def _predict(p, terms, model, geometry):
    """The render at the samples of :class:`~pbrfit.render.ShadingTerms` ``terms``."""
    f0, diffuse, roughness = _shading(model, p)
    return radiance_from_terms(terms, f0, diffuse, roughness, geometry)


def _best_scale(pred, target, weight, scale):
    """The camera scale that best maps the render onto the image, in closed form (variable
    projection): 1 (``"none"``), one factor for all channels (``"exposure"``) or one per
    channel (``"white-balance"``)."""
    if scale == "none":
        return jnp.ones(3, pred.dtype)
    w2 = jnp.square(weight)
    num, den = jnp.sum(w2 * pred * target, -1), jnp.sum(w2 * pred * pred, -1)
    if scale == "exposure":
        return jnp.full(3, jnp.sum(num) / jnp.maximum(jnp.sum(den), 1e-30))
    return num / jnp.maximum(den, 1e-30)


def _residuals(p, args, model, geometry, scale="none"):
    target, weight, terms = args
    pred = _predict(p, terms, model, geometry)
    return weight * (_best_scale(pred, target, weight, scale)[:, None] * pred - target)


def _profile_start(target, weight, terms, model, geometry):
    """A start for the solver from the roughness profile, in closed form.

    At a fixed roughness the render is ``u A + F0 B + C`` per channel
    (:class:`~pbrfit.render.ShadingTerms`), linear in ``u = diffuse (1 - F0) / pi`` and
    ``F0``: each of :data:`_PROFILE_ROUGHNESS` gets its 2x2 weighted least squares per
    channel, the best one is refined by 9 more between its neighbours and a parabola in log
    roughness, and (metallic workflow)
    the F0 and diffuse colour found are matched by the best of :data:`_PROFILE_METALLIC` and
    its albedo. The camera scale is left to the solver (it is solved in closed form there)."""
    w2 = jnp.square(weight)
    a = terms.diffuse_basis
    dt = target.dtype

    def colours(r):
        b, c = specular_bases(r, terms, geometry)
        y = target - c
        aa, ab, bb = jnp.sum(w2 * a * a, -1), jnp.sum(w2 * a * b, -1), jnp.sum(w2 * b * b, -1)
        ay, by = jnp.sum(w2 * a * y, -1), jnp.sum(w2 * b * y, -1)
        det = jnp.maximum(aa * bb - ab * ab, 1e-12 * aa * bb + 1e-30)
        f0 = jnp.clip((aa * by - ab * ay) / det, 0.0, 1.0)
        u = jnp.maximum((bb * ay - ab * by) / det, 0.0)
        diffuse = jnp.clip(jnp.pi * u / jnp.maximum(1.0 - f0, 1e-3), 0.0, 1.0)
        return f0, diffuse, b, c

    def cost(f0, diffuse, b, c):
        pred = (diffuse * (1.0 - f0) / jnp.pi)[:, None] * a + f0[:, None] * b + c
        return jnp.sum(w2 * jnp.square(pred - target))

    def profile(log_r):
        # one roughness after another (lax.map), not all at once (vmap): the terms of one
        # stay in cache, and the profile of a 64x64 batch of 16 takes 36 ms, not 110 ms
        costs = jax.lax.map(lambda lr: cost(*colours(jnp.exp(lr))), log_r)
        return jnp.where(jnp.isfinite(costs), costs, jnp.inf)

    # the coarse profile, then a finer one between the best point's neighbours, then a parabola
    log_r = jnp.log(jnp.asarray(_PROFILE_ROUGHNESS, dt))
    step = log_r[1] - log_r[0]
    best = log_r[jnp.argmin(profile(log_r))]
    fine = best + step * jnp.linspace(-1.0, 1.0, 9, dtype=dt)
    costs = profile(fine)
    j = jnp.clip(jnp.argmin(costs), 1, 7)
    c0, c1, c2 = costs[j - 1], costs[j], costs[j + 1]
    curv = c0 - 2.0 * c1 + c2
    ok = (jnp.argmin(costs) == j) & (curv > 0) & jnp.isfinite(curv)
    shift = jnp.where(ok, jnp.clip(0.5 * (c0 - c2) / jnp.where(ok, curv, 1.0), -1.0, 1.0), 0.0)
    r = jnp.clip(jnp.exp(fine[jnp.argmin(costs)] + jnp.where(ok, shift, 0.0) * step / 4.0),
                 _ROUGHNESS_MIN, 1.0)
    f0, diffuse, b, c = colours(r)
    if model == "specular":
        return jnp.concatenate([f0, diffuse, r[None]])
    # albedo (1 - m) = diffuse and 0.04 (1 - m) + m albedo = F0: for each m, the albedo that
    # best satisfies both, ranked by the cost on the data.
    ms = jnp.asarray(_PROFILE_METALLIC, dt)

    def albedo(m):
        return jnp.clip(((1.0 - m) * diffuse + m * (f0 - DIELECTRIC_F0 * (1.0 - m)))
                        / ((1.0 - m) ** 2 + m ** 2), 0.0, 1.0)

    def cost_m(m):
        al = albedo(m)
        return cost(DIELECTRIC_F0 * (1.0 - m) + m * al, al * (1.0 - m), b, c)

    m = ms[jnp.argmin(jax.vmap(cost_m)(ms))]
    return jnp.concatenate([albedo(m), m[None], r[None]])


_STATIC = ("model", "geometry", "scale", "max_steps")

#: Rounding noise of the float32 loss, per residual, in units of the image's mean squared: a
#: highlight 100x the mean carries ~1e-5 of rounding, so two evaluations of the same optimum
#: can differ by this much.
_LOSS_FLOOR = 1e-9


@functools.partial(jax.jit, static_argnames=("model", "geometry"))
def _start(target, weight, terms, coarse, *, model, geometry):
    """:func:`_profile_start` on the ``coarse`` samples."""
    sub = jax.tree_util.tree_map(lambda x: x[..., coarse], (target, weight, terms))
    return _profile_start(*sub, model, geometry)


@functools.partial(jax.jit, static_argnames=_STATIC + ("jac", "descent"))
def _lm(p_start, fixed, step_size, target, weight, terms, *, model, geometry, scale, max_steps, rtol, atol,
        jac="fwd", descent="qr-once"):
    """Levenberg-Marquardt (:mod:`pbrfit.solver`) from ``p_start`` and a trust region of
    ``step_size``, unbounded, with the parameters where ``fixed`` is True held at their start.
    Returns the parameters, the cost, optimistix's result code, whether the step limit stopped
    it, the number of steps, the gradient of the cost (for the active set) and the trust
    region's last size (for a fit that continues). ``jac`` and ``descent`` are the choices
    ``experiments/solver_choices.py`` measures (:func:`pbrfit.solver.least_squares`)."""
    from . import solver     # optimistix: imported only when this is traced

    args = (target, weight, terms)
    fn = lambda y, a: _residuals(jnp.where(fixed, p_start, y), a, model, geometry, scale)
    precision = (np.finfo(target.dtype).eps / np.finfo(np.float32).eps) ** 2
    value, result, hit_limit, steps, size = solver.least_squares(
        fn, p_start, args, rtol=rtol, atol=atol, floor=_LOSS_FLOOR * precision * target.size,
        step_size=step_size, max_steps=max_steps, jac=jac, descent=descent)
    p = jnp.where(fixed, p_start, value)
    cost_fn = lambda q: 0.5 * jnp.sum(jnp.square(_residuals(q, args, model, geometry, scale)))
    cost, grad = jax.value_and_grad(cost_fn)(p)
    return p, 2.0 * cost, result, hit_limit, steps, grad, size


#: The result code of a fit whose active set of bounds was still changing after its rounds.
_UNSTABLE = -1

#: How far past a bound a solved parameter may be and still count as on it (then clipped).
_BOUND_TOL = 1e-5


#: Fits solved side by side (vmapped) in one call of the solver, per device.
_LANES = 8


class _Lanes(NamedTuple):
    """Where a batch's fits are solved: ``count`` side by side (vmapped), on the default
    device, or, with a ``sharding`` over several devices, as one SPMD program whose batch axis
    is split over them (:mod:`jax.sharding`: each device solves ``count / devices`` lanes)."""
    count: int = _LANES
    sharding: Any = None

    @classmethod
    def over(cls, devices) -> _Lanes:
        """:data:`_LANES` lanes per device of ``devices`` (one: no sharding)."""
        if len(devices) == 1:
            return cls()
        mesh = jax.sharding.Mesh(np.asarray(devices), ("fits",))
        return cls(_LANES * len(devices), jax.sharding.NamedSharding(mesh, jax.sharding.PartitionSpec("fits")))

    def size(self, n: int) -> int:
        """The lanes a batch of ``n`` fits needs: ``count`` at most, a whole number per device."""
        if self.sharding is None:
            return min(self.count, n)
        d = len(self.sharding.mesh.devices.flat)
        return min(self.count, -(-n // d) * d)

    def put(self, tree, whole=False):
        """Host arrays placed for a call: split along their first (batch) axis over the devices,
        or, ``whole``, on each of them. Every process of a multi-host run holds all the host
        data (it runs the same fit_batch); each supplies the parts its own devices hold."""
        if self.sharding is None:
            return tree
        sharding = (jax.sharding.NamedSharding(self.sharding.mesh, jax.sharding.PartitionSpec())
                    if whole else self.sharding)

        def place(x):
            x = np.asarray(x)
            return jax.make_array_from_callback(x.shape, sharding, lambda index: x[index])
        return jax.tree_util.tree_map(place, tree)

    def get(self, tree):
        """A call's outputs as host arrays (gathered from every process of a multi-host run)."""
        if self.sharding is not None and jax.process_count() > 1:
            from jax.experimental import multihost_utils
            tree = multihost_utils.process_allgather(tree, tiled=True)
        return jax.tree_util.tree_map(np.asarray, tree)

#: Solver steps per call when more fits wait than there are lanes: a fit still running after
#: them continues (from where it stopped) in the next call, and a finished one gives its lane
#: to the next waiting fit, so that a slow fit holds up one lane, not a whole batch.
_SEGMENT = 4

def _solve_bounded(p, target, weight, terms, *, model, max_steps, rounds=4, lanes=_Lanes(),
                   segment=_SEGMENT, **opts):
    """:func:`_lm` inside the box, by an active set: solve; fix every free parameter that
    left the box on the bound it crossed and release every fixed one whose gradient points
    into the box; solve again, until the set stops changing (at most ``rounds`` times). Each
    round has ``max_steps`` steps.

    Works on a batch (``p`` is ``(B, P)``; ``target``, ``weight`` and ``terms`` have the batch
    axis first), :class:`_Lanes` ``lanes`` at a time. With more fits than lanes, the solver runs in
    segments of ``segment`` steps (a divisor of ``max_steps``) and a lane whose fit is done
    (or whose round is over) takes the next one: in a batch most fits take ~4 steps and a few
    (rough metals) ~40, and solving them all together for the slowest one's steps took 3x
    the steps needed (measured on 256 fits of 64x64)."""
    par = _PARAMS[model]
    lo, hi = np.asarray(par.lo), np.asarray(par.hi)
    p = np.array(p)
    n = len(p)
    count = lanes.size(n)
    seg = max_steps if n == 1 else max(d for d in range(1, min(segment, max_steps) + 1) if max_steps % d == 0)
    fixed = np.zeros(p.shape, bool)
    steps, round_steps, rounds_done = (np.zeros(n, np.int64) for _ in range(3))
    stable = np.zeros(n, bool)
    step_size = np.ones(n, target.dtype)
    cost = np.zeros(n)
    result = np.zeros(n, np.int64)
    waiting = list(range(n - 1, -1, -1))     # popped from the end: in order
    running: list[int] = []
    while waiting or running:
        while len(running) < count and waiting:
            running.append(waiting.pop())
        idx = np.array(running + running[:1] * (count - len(running)))
        args = lanes.put(_rows(idx, p.astype(target.dtype), fixed, step_size, target, weight, terms))
        out = lanes.get(_lm_batch(*args, model=model, max_steps=seg, **opts))
        q, c, res, limited, more, grad, size = (x[:len(running)] for x in out)
        still = []
        for k, j in enumerate(running):
            p[j], cost[j], result[j] = q[k], c[k], res[k]
            steps[j] += more[k]
            round_steps[j] += more[k]
            if limited[k] and round_steps[j] < max_steps:
                step_size[j] = size[k]          # the round goes on in the next segment
                still.append(j)
                continue
            # the round is over. Out by more than rounding (closer, clipping is all it takes):
            outside = ~fixed[j] & ((p[j] < lo - _BOUND_TOL) | (p[j] > hi + _BOUND_TOL))
            # pulled inwards harder than the free parameters' gradients (rounding noise at
            # their optimum): otherwise the bound is as good as the optimum and the set would
            # flip-flop
            noise = 10.0 * np.max(np.where(fixed[j], 0.0, np.abs(grad[k])))
            release = fixed[j] & (np.abs(grad[k]) > noise) & (((p[j] <= lo) & (grad[k] < 0))
                                                              | ((p[j] >= hi) & (grad[k] > 0)))
            stable[j] = not (outside | release).any()
            rounds_done[j] += 1
            if not stable[j] and rounds_done[j] < rounds:
                fixed[j] = (fixed[j] | outside) & ~release
                p[j] = np.clip(p[j], lo, hi)
                round_steps[j] = 0
                step_size[j] = 1.0
                still.append(j)
        running = still
    # an unstable active set is reported, not hidden: it counts as not converged
    result = np.where(stable, result, _UNSTABLE)
    return np.clip(p, lo, hi), cost, result, steps


@functools.partial(jax.jit, static_argnames=("model", "geometry", "scale"))
def _scaled_residuals(p, target, weight, terms, *, model, geometry, scale):
    """Camera scale and unweighted residuals ``k * render - image`` (what IRLS reweights)."""
    pred = _predict(p, terms, model, geometry)
    k = _best_scale(pred, target, weight, scale)
    return k, k[:, None] * pred - target


@functools.partial(jax.jit, static_argnames=("model", "geometry", "scale"))
def _evaluate(p, target, weight, terms, *, model, geometry, scale):
    """:func:`_scaled_residuals`, the Jacobian of the weighted residuals in the physical
    parameters plus ``log k`` (what the covariance needs), and those of F0 and the diffuse
    colour in the parameters (for their standard errors)."""
    k, r = _scaled_residuals(p, target, weight, terms, model=model, geometry=geometry, scale=scale)
    n_k = {"none": 0, "exposure": 1, "white-balance": 3}[scale]

    def explicit(q):
        pp, logk = q[:p.shape[0]], q[p.shape[0]:]
        kk = jnp.ones(3) if n_k == 0 else jnp.broadcast_to(jnp.exp(logk), (3,))
        return (weight * (kk[:, None] * _predict(pp, terms, model, geometry) - target)).reshape(-1)

    q = jnp.concatenate([p, jnp.log(jnp.maximum(k[:n_k], 1e-30))])
    d_f0, d_diffuse = jax.jacfwd(lambda pp: _shading(model, pp)[:2])(p)     # each (3, P)
    return k, r, jax.jacfwd(explicit)(q), d_f0, d_diffuse


#: Tuning constants of the robust losses (95% efficiency under Gaussian noise).
_ROBUST_C = {"huber": 1.345, "cauchy": 2.385}


def _robust_weights(u, loss):
    """IRLS weights of standardised residuals ``u`` for the Huber or Cauchy loss."""
    c = _ROBUST_C[loss]
    if loss == "huber":
        return np.where(u <= c, 1.0, c / np.maximum(u, 1e-12))
    return 1.0 / (1.0 + (u / c) ** 2)


class _Solution(NamedTuple):
    p: np.ndarray            # physical parameters
    k: np.ndarray            # camera scale per channel (1 when not fitted)
    residual: np.ndarray     # (M, 3) unweighted k * render - image, in the image's units
    weight: np.ndarray       # (M,) final weights (0 = left out)
    jac: np.ndarray          # Jacobian of the weighted residuals in (p, log k)
    cost: float              # weighted sum of squares, in the image's units squared
    result: int
    steps: int
    d_shading: tuple         # d F0 / dp and d diffuse / dp, each (3, P)


def _batched(fn, static_argnames, in_axes=0):
    """``fn`` vmapped over the leading (batch) axis of its arguments and jitted as a whole,
    once per shape: what :func:`_fit_batch_samples` calls, a :class:`_Lanes` group at a time
    (a batch of one: ``fn`` itself, unvmapped)."""
    @functools.partial(jax.jit, static_argnames=static_argnames)
    def run(*args, **kwargs):
        f = functools.partial(fn, **kwargs)
        axes = in_axes if isinstance(in_axes, tuple) else (in_axes,) * len(args)
        if all(jax.tree_util.tree_leaves(a)[0].shape[0] == 1 for a, ax in zip(args, axes) if ax == 0):
            # a batch of one (a single fit): the function itself, whose loops need no
            # batching (a vmapped loop runs while any lane runs, masking each step)
            squeeze = [jax.tree_util.tree_map(lambda x: x[0], a) if ax == 0 else a for a, ax in zip(args, axes)]
            return jax.tree_util.tree_map(lambda x: x[None], f(*squeeze))
        return jax.vmap(f, in_axes=in_axes)(*args)
    return run


def _rows(idx, *args):
    """Rows ``idx`` of each batch (host) array in ``args`` (the arrays themselves when ``idx``
    is all of them, in order: a single fit is not copied)."""
    def rows(x):
        return x if len(idx) == len(x) and np.array_equal(idx, np.arange(len(x))) else x[idx]
    return [jax.tree_util.tree_map(rows, a) for a in args]


def _in_lanes(run, n, lanes, *args, whole=(), **kwargs):
    """``run`` (a :func:`_batched` function) over all ``n`` fits of a batch, placed by the
    :class:`_Lanes` ``lanes`` (the last group padded with repeats), its outputs concatenated
    in order. ``args`` are host arrays with the batch axis first (each call gets its rows; a
    big array indexed inside the jit was 3x slower); ``whole`` follow them unbatched."""
    count = lanes.size(n)
    outs = []
    for start in range(0, n, count):
        idx = np.minimum(np.arange(start, start + count), n - 1)
        out = lanes.get(run(*lanes.put(_rows(idx, *args)), *lanes.put(whole, whole=True), **kwargs))
        outs.append(jax.tree_util.tree_map(lambda x: x[:n - start], out))
    return jax.tree_util.tree_map(lambda *x: np.concatenate(x), *outs)


_lm_batch = kept(_batched(_lm, _STATIC + ("rtol", "atol", "jac", "descent")), "fit.lm")
_start_batch = kept(_batched(_start, ("model", "geometry"), in_axes=(0, 0, 0, None)), "fit.start")
_scaled_residuals_batch = kept(_batched(_scaled_residuals, ("model", "geometry", "scale")), "fit.scaled_residuals")
_evaluate_batch = kept(_batched(_evaluate, ("model", "geometry", "scale")), "fit.evaluate")
_shading_terms_batch = kept(jax.jit(jax.vmap(shading_terms)), "fit.shading_terms")


def _fit_samples(target, valid, inc, coarse, **opts) -> _Solution:
    """The solver core over flat samples (pixel x image) of one fit, shared by :func:`fit`
    and :func:`pbrfit.dataset.fit_dataset`: :func:`_fit_batch_samples` of a batch of one."""
    batch = jax.tree_util.tree_map(lambda x: np.asarray(x)[None], (target, valid, inc))
    return _fit_batch_samples(*batch, coarse, **opts)[0]


def _fit_batch_samples(target, valid, inc, coarse, *, model, geometry, scale="none", loss="linear",
                       max_steps=256, rtol=1e-4, atol=1e-5, irls_steps=5, dtype="float32",
                       lanes=_Lanes()) -> list[_Solution]:
    """The solver core, vmapped over a batch: ``target`` ``(B, N, 3)``, ``valid`` ``(B, N)``,
    ``inc`` an :class:`~pbrfit.render.Incidence` of ``(B, N, L)``, placed by ``lanes``."""
    # Solve in units of each image's mean radiance, so that tolerances do not depend on the
    # exposure (radiance is linear in the lights' power; the parameters are unchanged).
    dt = np.dtype(dtype)
    target, valid = np.asarray(target, dt), np.asarray(valid, dt)
    unit = np.array([np.mean(t[v > 0]) if np.any(v > 0) else 1.0 for t, v in zip(target, valid)])
    unit = np.where(np.isfinite(unit) & (unit > 0), unit, 1.0).astype(dt)
    inc = jax.tree_util.tree_map(lambda x: np.asarray(x, dt), inc)
    n = len(target)
    terms = _in_lanes(_shading_terms_batch, n, lanes, inc)
    terms = terms._replace(irradiance=terms.irradiance / unit[:, None, None, None],
                           diffuse_basis=terms.diffuse_basis / unit[:, None, None])
    target = np.transpose(target, (0, 2, 1)) / unit[:, None, None]
    opts = dict(model=model, geometry=geometry, scale=scale)
    tol = dict(max_steps=max_steps, rtol=np.float32(rtol), atol=np.float32(atol))
    weight = valid
    coarse = jnp.asarray(coarse)
    p = _in_lanes(_start_batch, n, lanes, target, weight, terms, whole=(coarse,), model=model, geometry=geometry)
    p, cost, result, steps = _solve_bounded(p, target, weight, terms, lanes=lanes, **opts, **tol)
    if loss != "linear":
        done = np.zeros(len(p), bool)
        for _ in range(irls_steps):
            _, r = _in_lanes(_scaled_residuals_batch, n, lanes, p.astype(dt), target, valid, terms, **opts)
            u = np.sqrt(np.mean(np.square(np.asarray(r)), 1))                      # (B, N)
            sigma = np.array([1.4826 * np.median(ui[v > 0]) if np.any(v > 0) else 1.0
                              for ui, v in zip(u, valid)])
            sigma = np.where(sigma > 0, sigma, 1.0)
            w_new = valid * np.sqrt(_robust_weights(u / sigma[:, None], loss))
            weight = np.where(done[:, None], weight, w_new).astype(dt)
            p_new, cost_new, result_new, more = _solve_bounded(p, target, weight, terms, lanes=lanes, **opts, **tol)
            steps = steps + np.where(done, 0, more)
            cost, result = np.where(done, cost, cost_new), np.where(done, result, result_new)
            moved = np.max(np.abs(p_new - p), -1)
            p = np.where(done[:, None], p, p_new)
            done |= moved < 1e-4
            if done.all():
                break
    k, r, jac, d_f0, d_diffuse = _in_lanes(_evaluate_batch, n, lanes, p.astype(dt), target, weight, terms, **opts)
    par = _PARAMS[model]
    k, r, weight = (np.asarray(x, np.float64) for x in (k, r, weight))
    return [_Solution(np.clip(np.asarray(p[i], np.float64), par.lo, par.hi), k[i], r[i].T * unit[i],
                      weight[i], jac[i] * unit[i], float(cost[i]) * float(unit[i]) ** 2,
                      int(result[i]), int(steps[i]), (d_f0[i], d_diffuse[i]))
            for i in range(len(p))]


@dataclasses.dataclass(frozen=True)
class FitResult:
    """What :func:`fit` (or :func:`pbrfit.dataset.fit_dataset`) recovered, and how well.

    ``material`` holds the fitted parameters; ``stderr`` maps each parameter (and the derived
    ``f0``, ``diffuse`` and ``alpha``) to its standard error from the Gauss-Newton covariance
    ``sigma^2 (J^T J)^-1``, with ``sigma^2`` the residual variance (0 for a noise-free image),
    or None where the images do not constrain it. Colours are linear RGB; ``f0_srgb`` is F0
    encoded with the sRGB transfer function. ``exposure`` (image = exposure x render) and
    ``white_balance`` (per channel, green = 1) are set when they were fitted.
    """

    material: Material
    geometry: str
    stderr: dict[str, Any]
    rms: float
    converged: bool
    message: str
    iterations: int
    seconds: float
    n_pixels: int
    n_clipped: int
    loss: str = "linear"
    exposure: float | None = None
    white_balance: tuple[float, float, float] | None = None
    correlations: dict[str, float] = dataclasses.field(default_factory=dict)
    warnings: tuple[str, ...] = ()
    images: tuple[dict[str, Any], ...] | None = None
    holdout: dict[str, Any] | None = None

    @property
    def model(self) -> str:
        return self.material.model

    @property
    def identifiable(self) -> bool:
        """False when the images leave a parameter free, or let two trade off against each
        other (``warnings`` says which): the values are then one answer among many."""
        return not self.warnings

    @property
    def status(self) -> str:
        """``"converged"`` or ``"not converged"`` (a :class:`FitFailure` says ``"failed"``)."""
        return "converged" if self.converged else "not converged"

    @property
    def f0(self) -> tuple[float, float, float]:
        return self.material.f0

    @property
    def f0_srgb(self) -> tuple[float, float, float]:
        from .conventions import linear_to_srgb
        return tuple(float(x) for x in linear_to_srgb(self.f0))

    @property
    def alpha(self) -> float:
        return self.material.alpha

    @property
    def camera_scale(self) -> np.ndarray:
        """What the image records per channel relative to the render: exposure x white balance."""
        k = np.ones(3) * (1.0 if self.exposure is None else self.exposure)
        return k * (1.0 if self.white_balance is None else np.asarray(self.white_balance))

    def to_dict(self) -> dict[str, Any]:
        """The JSON of ``pbrfit fit --json``."""
        m = self.material
        d = {
            "schema": "pbrfit.result/1",
            "model": m.model, "geometry": self.geometry, "albedo": list(m.albedo),
            "metallic": m.metallic, "roughness": m.roughness, "alpha": m.alpha,
            "f0": list(m.f0), "f0_srgb": list(self.f0_srgb), "diffuse": list(m.diffuse),
            "stderr": self.stderr, "rms": self.rms, "status": self.status, "converged": self.converged,
            "identifiable": self.identifiable,
            "message": self.message, "iterations": self.iterations, "seconds": self.seconds,
            "pixels": self.n_pixels, "clipped_pixels": self.n_clipped, "loss": self.loss,
            "exposure": self.exposure,
            "white_balance": None if self.white_balance is None else list(self.white_balance),
            "correlations": self.correlations, "warnings": list(self.warnings),
        }
        if self.images is not None:
            d["images"] = list(self.images)
        if self.holdout is not None:
            d["holdout"] = self.holdout
        return d

    def summary(self) -> str:
        """A readable report: each parameter with its standard error."""
        m, se = self.material, self.stderr

        def pm(value, err):
            return f"{value:.4f} ± " + ("n/a" if err is None else f"{err:.4f}")

        def rgb(name, values, key=None):
            errs = se.get(key or name) or [None] * 3
            return f"  {name:<10}" + "  ".join(pm(v, e) for v, e in zip(values, errs))

        lines = [f"model {m.model}, geometry {self.geometry}, loss {self.loss}, "
                 f"{self.n_pixels} pixels fitted ({self.n_clipped} clipped left out)"]
        if m.model == "metallic":
            lines += [rgb("albedo", m.albedo), f"  {'metallic':<10}{pm(m.metallic, se['metallic'])}"]
        else:
            lines.append(rgb("diffuse", m.albedo))
        lines += [f"  {'roughness':<10}{pm(m.roughness, se['roughness'])}"
                  f"   (alpha = roughness^2 = {m.alpha:.4f})",
                  rgb("f0", m.f0),
                  f"  {'f0 (sRGB)':<10}" + "  ".join(f"{v:.4f}" for v in self.f0_srgb)]
        if self.exposure is not None:
            lines.append(f"  {'exposure':<10}{pm(self.exposure, se.get('exposure'))}"
                         f"   ({np.log2(self.exposure):+.2f} stops)")
        if self.white_balance is not None:
            lines.append(rgb("white bal.", self.white_balance, "white_balance"))
        lines.append(f"  rms residual {self.rms:.3g}, {self.iterations} iterations, {self.seconds:.2f} s")
        if self.holdout is not None:
            h = self.holdout
            lines.append(f"  held-out relative rms {h['relative_rms']:.4f} on {len(h['test_images'])} "
                         f"images (Lambertian baseline {h['lambertian_relative_rms']:.4f})")
        if self.correlations:
            lines.append("  correlations " + ", ".join(f"{k} {v:+.2f}" for k, v in self.correlations.items()))
        lines.append("  converged" if self.converged else f"  NOT CONVERGED: {self.message}")
        lines += [f"  warning: {w}" for w in self.warnings]
        return "\n".join(lines)


#: The fewest usable sphere pixels a fit accepts.
_MIN_PIXELS = 10

#: The error for an image that no light reaches.
_NOTHING_LIT = ("the scene's lights reach no visible pixel of the sphere (each is behind it or has zero "
                "power): nothing to fit; put a light on the camera's side")


def _check_lit(inc, weight, lights):
    """Refuse a fit where no light reaches any usable sample (every parameter would be free)."""
    lit = (np.asarray(inc.n_dot_l) > 0) & (np.asarray(lights.power).max(-1) > 0)      # (N, L)
    if not np.any(lit[np.asarray(weight) > 0]):
        raise InputError(_NOTHING_LIT)


def _coarse(n: int, target: int = 4096) -> np.ndarray:
    """Every k-th of ``n`` samples, about ``target`` of them: where the profile start looks."""
    return np.arange(0, n, max(1, n // target))


def _pixels_to_fit(image, scene: Scene, mask, geom):
    """Linear targets and 0/1 weights at the sphere pixels ``geom`` (the scene's
    :func:`~pbrfit.render.pixel_geometry`), after checking the image."""
    clipped = None
    if isinstance(image, Image):
        pixels, clipped, name = image.pixels, image.clipped, image.path
    else:
        pixels, name = np.asarray(image, dtype=np.float32), "the image"
    if pixels.ndim == 2:
        pixels = np.repeat(pixels[..., None], 3, axis=-1)
    if pixels.ndim != 3 or pixels.shape[-1] != 3:
        raise InputError(f"{name} has shape {pixels.shape}; pass an RGB image of shape (height, width, 3)")
    h, w = scene.shape
    if pixels.shape[:2] != (h, w):
        raise InputError(f"{name} is {pixels.shape[1]}x{pixels.shape[0]} pixels but the scene's camera is "
                         f"{w}x{h}; pass a scene whose camera matches the image")
    # only the sphere's pixels are looked at (a 256x256 image: 51k of 65k, and no full-image copies)
    idx = np.flatnonzero(geom.mask)
    keep = np.ones(len(idx), bool)
    if mask is not None:
        mask = np.asarray(mask, dtype=bool)
        if mask.shape != (h, w):
            raise InputError(f"mask has shape {mask.shape} but the image is {h}x{w}; pass a mask of the image's size")
        keep = mask.ravel()[idx]
    values = pixels.reshape(-1, 3)[idx]
    # NaN or Inf only matter where they would be fitted (the background and masked-out pixels
    # may hold anything)
    bad = ~np.isfinite(values).all(-1) & keep
    if bad.any():
        raise InputError(f"{name} has {int(bad.sum())} NaN or Inf pixels; repair the image (or mask "
                         "them out) before fitting")
    target = np.where(keep[:, None], values, 0.0).astype(np.float32)
    n_sphere = len(idx)
    if 0 < n_sphere < _MIN_PIXELS:
        raise InputError(f"the sphere covers only {n_sphere} pixel{'s' * (n_sphere != 1)} of the {w}x{h} image, "
                         f"fewer than the {_MIN_PIXELS} a fit needs; use a larger image")
    n_clipped = 0
    if clipped is not None:
        on_sphere = clipped.ravel()[idx]
        n_clipped = int((keep & on_sphere).sum())
        keep &= ~on_sphere
    if n_sphere == 0:
        raise InputError("the sphere covers no pixel of the image; check the scene's sphere and camera")
    weight = keep.astype(np.float32)
    if weight.sum() < _MIN_PIXELS:
        raise InputError(f"only {int(weight.sum())} sphere pixels are usable (clipped or masked out); "
                         "use a darker exposure or a larger mask")
    if not np.any(target[weight > 0] > 0):
        raise InputError(f"{name} is black on every usable sphere pixel: nothing to fit; check the exposure "
                         "and the lights")
    return target, weight, n_clipped


def fit(image, scene: Scene, *, model: str = "metallic", geometry: str = "schlick-ggx",
        mask=None, scale: str = "none", loss: str = "linear", max_steps: int = 256,
        rtol: float = 1e-4, atol: float = 1e-5, dtype: str = "float32") -> FitResult:
    """Recover a material from an image of the scene's sphere.

    Parameters
    ----------
    image
        An :class:`~pbrfit.imageio.Image` from :func:`~pbrfit.imageio.read_image` (its clipped
        pixels are left out) or an array ``(height, width, 3)`` of **linear** radiance.
    scene
        The camera, sphere and lights the image was taken with.
    model
        ``"metallic"`` (albedo, metallic, roughness) or ``"specular"`` (F0, diffuse albedo,
        roughness).
    geometry
        ``"schlick-ggx"`` (the lecture's, default) or ``"smith-ggx"``.
    mask
        Optional boolean ``(height, width)`` array; False pixels are left out.
    scale
        Camera unknowns to solve for: ``"none"`` (the scene's lights and exposure are exact),
        ``"exposure"`` (one unknown factor) or ``"white-balance"`` (one per channel).
    loss
        ``"linear"`` least squares, or the robust ``"huber"`` / ``"cauchy"`` (iteratively
        reweighted) against outliers such as interreflections and dust.
    max_steps, rtol, atol
        Levenberg-Marquardt step limit and tolerances (RMS norm, on the parameters and on the
        residuals in units of the image's mean).
    dtype
        ``"float32"`` (default) or ``"float64"``, which needs JAX's 64-bit mode
        (``JAX_ENABLE_X64=1``): rounding then no longer limits noise-free fits of very sharp
        highlights, where one float32 step of ``n.h`` moves the GGX peak by ~2%.
    """
    start = time.perf_counter()
    check_options(model, geometry, scale, loss)
    dtype = check_dtype(dtype)
    inc, target, weight, n_clipped = _prepare(image, scene, mask, dtype)
    sol = _fit_samples(target, weight, inc, _coarse(len(target)), model=model, geometry=geometry,
                       scale=scale, loss=loss, max_steps=max_steps, rtol=rtol, atol=atol, dtype=dtype)
    return make_result(sol, model=model, geometry=geometry, scale=scale, loss=loss,
                       n_clipped=n_clipped, seconds=time.perf_counter() - start)


def _prepare(image, scene: Scene, mask, dtype: str, samples=None):
    """What one image gives the solver: the incidence at its usable sphere pixels (in
    ``dtype``: the geometry itself in float64, not float32 values widened), their targets and
    0/1 weights, and the number of clipped pixels left out. Shared by :func:`fit` and
    :func:`fit_batch`, which passes the :func:`_scene_samples` of a scene it has seen."""
    geom, lights, inc = _scene_samples(scene, dtype) if samples is None else samples
    target, weight, n_clipped = _pixels_to_fit(image, scene, mask, geom)
    _check_lit(inc, weight, lights)
    return inc, target, weight, n_clipped


def _scene_samples(scene: Scene, dtype: str):
    """What the scene alone decides: the sphere's pixels, the lights and the
    incidence there (the same for every image of the scene; a mask only changes weights)."""
    geom = pixel_geometry(scene, dtype)
    idx = np.flatnonzero(geom.mask)
    lights = light_arrays(scene)
    lights = lights._replace(**{k: np.asarray(v, dtype) for k, v in lights._asdict().items()})
    inc = incidence_kept(geom.normal.reshape(-1, 3)[idx], geom.position.reshape(-1, 3)[idx], lights)
    return geom, lights, inc


@dataclasses.dataclass(frozen=True)
class FitFailure:
    """An element of :func:`fit_batch` that could not be fitted; ``message`` says why (the
    same one-line message :func:`fit` would raise as an :class:`~pbrfit.errors.InputError`)."""

    message: str
    status: str = "failed"
    converged: bool = False

    def to_dict(self) -> dict[str, Any]:
        return {"schema": "pbrfit.result/1", "status": "failed", "converged": False, "error": self.message}


def _chunk_size(n_samples: int, n_params: int, budget_bytes: float) -> int:
    """How many fits of ``n_samples`` samples fit in ``budget_bytes`` of the largest array of
    a batch (the Jacobian of the standard errors, float32)."""
    return max(1, int(budget_bytes // (n_samples * 3 * (n_params + 3) * 4 * 4)))


def _solve_chunk(chunk, lanes, size, n_samples, opts) -> list[_Solution]:
    """:func:`_fit_batch_samples` of ``chunk`` (:func:`_prepare` d images), placed by
    ``lanes``, each padded to ``n_samples`` samples (zeros of weight 0: they add nothing to any
    sum of the fit). A chunk of fewer images than lanes is padded with repeats of its last one
    (up to ``size``, the full chunk's), so that a short last chunk runs the same compiled
    lanes; a longer one needs no padding, its lanes take the fits in turn."""
    def pad(x):
        x = np.asarray(x)
        return np.concatenate([x, np.zeros((n_samples - len(x),) + x.shape[1:], x.dtype)])

    padded = chunk + [chunk[-1]] * (min(size, lanes.count) - len(chunk))
    inc = jax.tree_util.tree_map(lambda *a: np.stack([pad(x) for x in a]), *[it[1] for it in padded])
    target = np.stack([pad(it[2]) for it in padded])
    valid = np.stack([pad(it[3]) for it in padded])
    return _fit_batch_samples(target, valid, inc, _coarse(n_samples), lanes=lanes, **opts)[:len(chunk)]


def fit_batch(images, scenes, *, model: str = "metallic", geometry: str = "schlick-ggx",
              masks=None, scale: str = "none", loss: str = "linear", max_steps: int = 256,
              rtol: float = 1e-4, atol: float = 1e-5, chunk_size: int = 256,
              memory_budget: float = 512e6, devices=None, dtype: str = "float32",
              threads: int | None = None) -> list:
    """:func:`fit` over many images at once: vmapped, sharded over ``devices`` (all of JAX's
    devices by default, every host's in a multi-host run) with :mod:`jax.sharding`, in chunks
    so that memory stays bounded for any number of images. On several devices each call is
    one SPMD program whose lanes are split over them, :data:`_LANES` per device.

    ``images`` is a sequence of images (arrays or :class:`~pbrfit.imageio.Image`) or one array
    ``(B, H, W, 3)``; ``scenes`` one :class:`~pbrfit.scene.Scene` for all or one per image;
    ``masks`` None or one per image. Returns one entry per image, in order: a
    :class:`FitResult` (check ``converged``) or a :class:`FitFailure` for an image that cannot
    be fitted -- one bad image never fails the others. Images with the same number of
    lights share one compiled solver (sample counts are padded up to a multiple of 256).
    ``chunk_size`` bounds the images held prepared at once, and ``memory_budget`` (bytes)
    lowers it for large images. Within a chunk, :data:`_LANES` fits per device are solved side by side,
    and a lane whose fit is done takes the next one (:func:`_solve_bounded`), so that a slow
    fit (a rough metal: ~40 steps against ~4) holds up one lane, not the whole chunk.
    ``threads`` (2 by default; 1 in a multi-host run, whose processes must issue their
    programs in the same order) split each chunk between that many lane schedulers running at
    once, so that one's Python (scheduling, results) overlaps another's solve: 1024 fits of
    64x64 took 10.3 s with one and 7.8 s with two on a 2-core CPU (identical results).
    """
    check_options(model, geometry, scale, loss)
    dtype = check_dtype(dtype)
    images = list(images)
    n = len(images)
    scenes = list(scenes) if isinstance(scenes, (list, tuple)) else [scenes] * n
    masks = [None] * n if masks is None else list(masks)
    if len(scenes) != n or len(masks) != n:
        raise InputError(f"fit_batch got {n} images but {len(scenes)} scenes and {len(masks)} masks; "
                         "pass one scene (or one per image) and one mask per image")
    devices = list(jax.devices() if devices is None else devices)
    lanes = _Lanes.over(devices)
    workers = (1 if jax.process_count() > 1 else 2) if threads is None else int(threads)
    if workers < 1:
        raise InputError(f"fit_batch got threads={threads}; pass 1 or more (or None for the default)")
    out: list = [None] * n
    groups: dict[int, list] = {}
    seen: dict[int, Any] = {}      # one scene for many images: its samples computed once
    for i in range(n):
        try:
            if id(scenes[i]) not in seen:
                seen[id(scenes[i])] = _scene_samples(scenes[i], dtype)
            inc, target, weight, n_clipped = _prepare(images[i], scenes[i], masks[i], dtype, seen[id(scenes[i])])
        except InputError as e:
            out[i] = FitFailure(str(e))
            continue
        groups.setdefault(inc.n_dot_l.shape[-1], []).append((i, inc, target, weight, n_clipped))
    n_params = len(_PARAMS[model].names)
    opts = dict(model=model, geometry=geometry, scale=scale, loss=loss, max_steps=max_steps,
                rtol=rtol, atol=atol, dtype=dtype)
    for items in groups.values():
        n_samples = -(-max(len(it[2]) for it in items) // 256) * 256
        size = min(chunk_size, _chunk_size(n_samples, n_params, memory_budget), len(items))
        for start in range(0, len(items), size):
            chunk = items[start:start + size]
            t0 = time.perf_counter()
            parts = [chunk[k::workers] for k in range(min(workers, len(chunk)))]

            def solve(part):
                with jax.default_device(devices[0]) if len(devices) == 1 else contextlib.nullcontext():
                    solved = _solve_chunk(part, lanes, -(-size // workers), n_samples, opts)
                done = []
                for it, sol in zip(part, solved):
                    if not np.all(np.isfinite(sol.p)):
                        done.append((it[0], FitFailure("the fit produced non-finite parameters; check the "
                                                       "image and scene")))
                        continue
                    m = len(it[2])
                    sol = sol._replace(residual=sol.residual[:m], weight=sol.weight[:m],
                                       jac=sol.jac.reshape(3, n_samples, -1)[:, :m].reshape(3 * m, -1))
                    done.append((it[0], make_result(sol, model=model, geometry=geometry, scale=scale,
                                                    loss=loss, n_clipped=it[4], seconds=0.0)))
                return done

            with concurrent.futures.ThreadPoolExecutor(len(parts)) as pool:
                done = [pair for part in pool.map(solve, parts) for pair in part]
            seconds = (time.perf_counter() - t0) / len(chunk)
            for i, result in done:
                out[i] = dataclasses.replace(result, seconds=seconds) if isinstance(result, FitResult) else result
    return out


def check_dtype(dtype) -> str:
    """``"float32"`` or ``"float64"`` (the latter only in JAX's 64-bit mode)."""
    name = np.dtype(dtype).name if dtype in ("float32", "float64", np.float32, np.float64) else str(dtype)
    if name not in ("float32", "float64"):
        raise InputError(f"unknown dtype {dtype!r}; choose float32 or float64")
    if name == "float64" and not jax.config.jax_enable_x64:
        raise InputError("float64 needs JAX's 64-bit mode: set JAX_ENABLE_X64=1 in the environment "
                         "(or call jax.config.update('jax_enable_x64', True) before the first fit)")
    return name


def check_options(model, geometry, scale="none", loss="linear"):
    if model not in MODELS:
        raise InputError(f"unknown model {model!r}; choose one of {', '.join(MODELS)}")
    check_geometry(geometry)
    if scale not in SCALES:
        raise InputError(f"unknown scale {scale!r}; choose one of {', '.join(SCALES)}")
    if loss not in LOSSES:
        raise InputError(f"unknown loss {loss!r}; choose one of {', '.join(LOSSES)}")


def _message(result: int) -> str:
    if result == 0:
        return "converged"
    if result == _UNSTABLE:
        return "the set of parameters held on their bounds was still changing after 4 rounds"
    from .solver import message
    return message(result) or "converged"


def make_result(sol: _Solution, *, model, geometry, scale, loss, n_clipped, seconds, **extra) -> FitResult:
    """A :class:`FitResult` from the solver core's solution."""
    p = sol.p
    if not np.all(np.isfinite(p)):     # never passed off as an answer
        raise InputError("the fit produced non-finite parameters; check the image and scene")
    used = sol.weight > 0
    n_res = 3 * int(used.sum())
    rms = float(np.sqrt(np.sum(np.square(sol.residual[used])) / max(n_res, 1)))
    stderr, correlations, warnings = _standard_errors(model, scale, p, sol.k, sol.jac, sol.cost, n_res,
                                                      sol.d_shading)
    if model == "metallic":
        material = Material.metallic_workflow(p[:3], p[3], p[4])
    else:
        material = Material.specular_workflow(p[:3], p[3:6], p[6])
    exposure = white_balance = None
    if scale == "exposure":
        exposure = float(sol.k[0])
    elif scale == "white-balance":
        exposure = float(sol.k[1])
        white_balance = tuple(float(v) for v in sol.k / sol.k[1])
    return FitResult(
        material=material, geometry=geometry, stderr=stderr, rms=rms,
        converged=sol.result == 0, message=_message(sol.result),
        iterations=sol.steps, seconds=seconds, n_pixels=int(used.sum()), n_clipped=n_clipped,
        loss=loss, exposure=exposure, white_balance=white_balance, correlations=correlations,
        warnings=tuple(warnings), **extra)


_LABELS = {"albedo_r": "albedo (red)", "albedo_g": "albedo (green)", "albedo_b": "albedo (blue)",
           "f0_r": "F0 (red)", "f0_g": "F0 (green)", "f0_b": "F0 (blue)",
           "diffuse_r": "diffuse (red)", "diffuse_g": "diffuse (green)", "diffuse_b": "diffuse (blue)",
           "log_exposure": "exposure", "log_scale_r": "red scale", "log_scale_g": "green scale",
           "log_scale_b": "blue scale"}


def _standard_errors(model, scale, p, k, jac, cost, n_res, d_shading):
    """Gauss-Newton standard errors of the parameters and of F0, diffuse, alpha and the camera
    scale; the strong correlations; and plain-words warnings about what the images do not
    determine. A standard error is None for a parameter the images do not constrain (its
    Jacobian column is zero), and for all of them when the rest of ``J^T J`` is singular."""
    names = list(_PARAMS[model].names) + {"none": [], "exposure": ["log_exposure"],
                                          "white-balance": ["log_scale_r", "log_scale_g", "log_scale_b"]}[scale]
    n_p = len(p)
    sigma2 = cost / max(n_res - len(names), 1)
    jac = np.asarray(jac, np.float64)
    jtj = jac.T @ jac
    d = np.sqrt(np.diag(jtj))
    free = d > 1e-9 * d.max()       # a zero Jacobian column: the image says nothing of it
    cov = np.full_like(jtj, np.nan)
    corr = None
    sub = jtj[np.ix_(free, free)] / np.outer(d[free], d[free])
    warnings = [f"{_LABELS.get(n, n)} is not constrained by the images: no pixel responds to it"
                for n, f in zip(names, free) if not f]
    if free.any() and np.linalg.cond(sub) < 1e12:
        inv = np.linalg.inv(sub)
        cov[np.ix_(free, free)] = sigma2 * inv / np.outer(d[free], d[free])
        dd = np.sqrt(np.diag(inv))
        corr = np.full_like(jtj, np.nan)
        corr[np.ix_(free, free)] = inv / np.outer(dd, dd)
    else:
        cov = None
        warnings.append("the parameters are not identifiable together from these images "
                        "(the normal equations are singular); fix some of them or add lights")

    def se_of(fn):
        if cov is None:
            return [None] * 3
        g = np.asarray(fn, np.float64)
        # only the parameters a derived value depends on count (0 * nan would poison it)
        var = [g[i][g[i] != 0] @ cov[:n_p, :n_p][np.ix_(g[i] != 0, g[i] != 0)] @ g[i][g[i] != 0]
               for i in range(len(g))]
        return [float(np.sqrt(max(v, 0.0))) if np.isfinite(v) else None for v in var]

    def se(i):
        if cov is None or not np.isfinite(cov[i, i]):
            return None
        return float(np.sqrt(max(cov[i, i], 0.0)))

    rough_se = se(n_p - 1)
    d_f0, d_diffuse = d_shading
    out = {"f0": se_of(d_f0),
           "diffuse": se_of(d_diffuse),
           "roughness": rough_se,
           "alpha": None if rough_se is None else 2.0 * float(p[-1]) * rough_se}
    if model == "metallic":
        out["albedo"] = [se(i) for i in range(3)]
        out["metallic"] = se(3)
    else:
        out["albedo"] = out["diffuse"]
    if scale == "exposure":
        e = se(n_p)
        out["exposure"] = None if e is None else float(k[0]) * e
    elif scale == "white-balance":
        e = se(n_p + 1)
        out["exposure"] = None if e is None else float(k[1]) * e
        wb = []
        for c in range(3):
            if cov is None or c == 1:
                wb.append(None if cov is None else 0.0)
                continue
            var = cov[n_p + c, n_p + c] + cov[n_p + 1, n_p + 1] - 2 * cov[n_p + c, n_p + 1]
            wb.append(float(k[c] / k[1] * np.sqrt(max(var, 0.0))) if np.isfinite(var) else None)
        out["white_balance"] = wb
    correlations = {}
    if corr is not None:
        for i in range(len(names)):
            for j in range(i + 1, len(names)):
                c = corr[i, j]
                if np.isfinite(c) and abs(c) > 0.9:
                    pair = f"{_LABELS.get(names[i], names[i])} / {_LABELS.get(names[j], names[j])}"
                    correlations[pair] = round(float(c), 4)
    strong = sorted(((abs(c), pair, c) for pair, c in correlations.items() if abs(c) > 0.98), reverse=True)
    if strong:
        shown = ", ".join(f"{pair} ({c:+.3f})" for _, pair, c in strong[:3])
        more = f" and {len(strong) - 3} more pairs" if len(strong) > 3 else ""
        warnings.append(f"parameters trade off against each other: {shown}{more}; the images can hardly "
                        "tell them apart: fix one of them (e.g. a known exposure) or add lights")
    if rough_se is not None and rough_se > 0.1:
        warnings.append(f"roughness is poorly constrained (± {rough_se:.2f}): the images show no clear "
                        "highlight")
    return out, correlations, warnings
