"""The fit, stage by stage, as the README's "How the fit works" tells it.

``solve_batch(samples...)``:

0. **Units.** Targets and shading terms are divided by each image's mean radiance, so that
   tolerances do not depend on the exposure (radiance is linear in the lights' power; the
   parameters are unchanged).
1. **Shading terms, once** (:func:`pbrfit.shading.shading_terms`): the part of the light
   loop that no parameter changes.
2. **A start from the roughness profile** (:mod:`pbrfit.fitting.start`).
3. **Levenberg-Marquardt** (:mod:`pbrfit.fitting.lm`, :mod:`pbrfit.fitting.solver`) ...
4. ... **inside the bounds by an active set** (:mod:`pbrfit.fitting.active_set`), scheduled over
   lanes and devices (:mod:`pbrfit.fitting.schedule`); for a robust loss, reweighted
   (:mod:`pbrfit.fitting.robust`); a least-squares fit that stopped short of its optimum solved
   again from its Gauss-Newton step (:data:`SHORT_DISTANCE`).
5. **Residuals and J^T J at the solution**, in the image's units: from the solver's last call
   for a least-squares fit without a camera scale (:func:`from_solver`), else from the
   Jacobian there (:func:`evaluated`); what :func:`to_result` turns into standard errors
   (:mod:`pbrfit.fitting.uncertainty`) and a :class:`~pbrfit.result.FitResult`.
"""

from __future__ import annotations

import threading
from typing import NamedTuple

import jax
import numpy as np

from ..aot import host_empty, padded_size
from ..errors import InputError
from ..geometry import Incidence
from ..report import warning_text
from ..result import FitResult, Stop
from .diagnosis import clipped_caveat, f82_caveat, tint_caveat, weighted_squares
from .lm import import_solver_ahead
from .objective import sandwich_weights
from .options import Options
from .robust import irls
from .samples import any_channel
from .schedule import (
    AtSolution,
    Lanes,
    evaluate_batch,
    evaluate_gram_batch,
    in_lanes,
    pad_samples,
    padded_incidence,
    resident,
    shading_terms_batch,
    solve_bounded,
    start_batch,
    take_rows,
)
from .uncertainty import float32_enough, from_optimum, gram, leverages, standard_errors, summed_gram

#: Fits of at most this many samples (a 256x256 image's sphere has 53 k) take the standard errors'
#: ``J^T J`` from their Jacobian (:func:`~pbrfit.fitting.objective.evaluate`); of more (a dense
#: photograph set), from float32 parts (:func:`~pbrfit.fitting.objective.evaluate_gram`).
GRAM_WHOLE = 1 << 16

#: Why a fit can end with non-finite parameters: the image and the lights disagree in scale.
NON_FINITE = ("the fit produced non-finite parameters: the image and the scene's lights differ in brightness by "
              "more than float32 can fit; check camera.exposure (in stops) and the lights' intensities")

__all__ = ["GRAM_WHOLE", "KEPT_TERMS", "KEPT_TERMS_BYTES", "NON_FINITE", "RESTARTS", "SHORT_DISTANCE", "SHORT_STEP",
           "Solution", "evaluated", "first_samples", "from_solver", "scene_terms", "solve", "solve_batch", "to_result"]


class Solution(NamedTuple):
    """The solver core's answer for one fit, in the image's units."""

    p: np.ndarray            # physical parameters, in the box
    k: np.ndarray            # camera scale per channel (1 when not fitted)
    residual: np.ndarray     # (M, 3) unweighted k * render - image, in the fit's dtype (0 at channels of weight 0
                             # when it comes from the solver: from_solver)
    weight: np.ndarray       # (M, 3) final weights per channel (0 = left out: masked out, or a clipped channel)
    jtj: np.ndarray          # float64 J^T J of the weighted residuals in (p, log k)
    cost: float              # weighted sum of squares, in the image's units squared
    result: int              # a pbrfit.result.Stop code
    steps: int
    d_shading: tuple         # d F0 / dp and d diffuse / dp, each (3, P)
    short: float | None = None   # its distance to its Gauss-Newton model's optimum, where solving again
                                 # did not get nearer (:func:`_to_optimum`): said in its warnings
    meat: np.ndarray | None = None   # float64 sum of w_i J_i^T J_i (the sandwich covariance's middle), as jtj
    bread: np.ndarray | None = None  # a robust fit's: the loss's Hessian in the Gauss-Newton sense (None: jtj)


def solve(target, weight, inc: Incidence, coarse, options: Options, initial=None) -> Solution:
    """:func:`solve_batch` of one fit: ``target`` ``(N, 3)``, ``weight`` ``(N, 3)`` (per channel), ``inc`` of
    ``(N, L)``, the profile start looking at the samples ``coarse``, or ``initial`` ``(P,)`` instead
    where given (a solution of a narrower model: the fit's cost can then only go down from
    it). The samples are padded to
    :func:`~pbrfit.aot.padded_size` (weight 0: they add nothing to any sum), and so are the
    start's (with a padded sample), so that another image size or mask mostly runs the programs
    already compiled."""
    n = len(target)
    size = padded_size(n + 1)       # at least one padded sample, where the start's padding points
    terms = scene_terms(inc, n, size, options.dtype)
    batch = pad_samples([(target, weight, inc if terms is None else None)], size, 1)
    coarse = np.asarray(coarse, np.int32)
    coarse = np.concatenate([coarse, np.full(padded_size(len(coarse)) - len(coarse), n, np.int32)])
    initial = None if initial is None else np.asarray(initial)[None]
    return first_samples(solve_batch(*batch, coarse, options, terms=terms, initial=initial)[0], n)


#: The shading terms of the last few scenes' samples (:func:`scene_terms`), newest first:
#: ``(incidence, padded size, dtype, terms, bytes)``, at most :data:`KEPT_TERMS` scenes' and
#: :data:`KEPT_TERMS_BYTES` in all (a 1024x1024 sphere's under three lights: 82 MB, which a fit
#: of it made again each time: 200-240 ms a fit kept, 256-282 made, interleaved runs).
_KEPT_TERMS: list = []
_KEEPING = threading.Lock()         # fits in several threads keep and give up terms one at a time
KEPT_TERMS, KEPT_TERMS_BYTES = 4, 1 << 28


def scene_terms(inc: Incidence, n: int, size: int, dtype):
    """The shading terms of one fit's ``n`` samples padded to ``size``, on the device, with a
    batch axis, made once for a scene's own incidence and kept for its next fits (a read-only
    incidence is a scene's, shared by all its fits: :func:`~pbrfit.fitting.samples.scene_samples`;
    the terms depend on the scene alone: an image's mask and clipping are its weights). None for
    any other incidence: the fit makes its terms itself."""
    if any(not isinstance(x, np.ndarray) or x.flags.writeable for x in jax.tree_util.tree_leaves(inc)):
        return None
    for kept_inc, kept_size, kept_dtype, terms, _ in _KEPT_TERMS:
        if kept_inc is inc and kept_size == size and kept_dtype == dtype:
            return terms
    padded = padded_incidence([jax.tree_util.tree_map(lambda x: np.asarray(x, dtype), inc)], n, size)
    terms = shading_terms_batch(padded)
    nbytes = sum(x.nbytes for x in jax.tree_util.tree_leaves(terms))
    if nbytes <= KEPT_TERMS_BYTES:
        with _KEEPING:
            _KEPT_TERMS.insert(0, (inc, size, dtype, terms, nbytes))
            while len(_KEPT_TERMS) > KEPT_TERMS or sum(kept[-1] for kept in _KEPT_TERMS) > KEPT_TERMS_BYTES:
                _KEPT_TERMS.pop()
    return terms


def first_samples(sol: Solution, m: int) -> Solution:
    """``sol`` of padded samples cut back to the first ``m``: the fit's own."""
    return sol._replace(residual=sol.residual[:m], weight=sol.weight[:m])


def solve_batch(target, valid, inc: Incidence, coarse, options: Options, lanes: Lanes = Lanes(),
                terms=None, initial=None) -> list[Solution]:
    """The solver core over a batch: ``target`` ``(B, N, 3)``, ``valid`` ``(B, N, 3)`` (0/1 per
    channel; transposed to ``(B, 3, N)`` with the target for the device), ``inc``
    an :class:`~pbrfit.geometry.Incidence` as :func:`~pbrfit.fitting.schedule.pad_samples`
    lays it out (cosines ``(B, L, N)``, radiance ``(B, N, L, 3)``), placed by ``lanes``; or,
    instead of ``inc``, its shading ``terms`` when already made (:func:`scene_terms`); ``initial``
    ``(B, P)``: each fit's start, taken instead of the profile start's (which still puts the
    terms in the images' units)."""
    if terms is None and np.shape(inc.n_dot_l)[1:] != np.shape(inc.radiance)[2:0:-1]:
        raise ValueError(f"solve_batch takes the incidence as pad_samples lays it out (cosines (B, L, N), radiance "
                         f"(B, N, L, 3)); got cosines {np.shape(inc.n_dot_l)} and radiance {np.shape(inc.radiance)}")
    import_solver_ahead()
    dt = np.dtype(options.dtype)
    target, valid = np.asarray(target, dt), np.asarray(valid, dt)
    if valid.shape != target.shape:
        raise ValueError(f"solve_batch takes weights per channel, of the target's shape {target.shape}; got "
                         f"{valid.shape}")
    used = (valid > 0).astype(dt)       # each image's mean over its channels used, by a dot product (a masked
    with np.errstate(divide="ignore", invalid="ignore"):           # mean took 32 ms of 1.77 M samples)
        unit = np.array([np.vdot(u, t) for u, t in zip(used, target)]) / used.sum((1, 2))
    unit = np.where(np.isfinite(unit) & (unit > 0), unit, 1.0).astype(dt)
    n = len(target)
    if terms is None:
        inc = jax.tree_util.tree_map(lambda x: np.asarray(x, dt), inc)
        terms = in_lanes(shading_terms_batch, n, lanes, inc, host=False)
    # C-contiguous and aligned, so that no program call copies it (pbrfit.aot.host_empty)
    target = np.divide(np.transpose(target, (0, 2, 1)), unit[:, None, None],
                       out=host_empty((n, target.shape[2], target.shape[1]), dt))
    transposed = host_empty(target.shape, dt)      # the weights laid out as the target
    np.copyto(transposed, np.transpose(valid, (0, 2, 1)))
    valid = weights = transposed    # on the host: each fit's weights taken from them (no device op per fit)
    if resident(n, lanes):      # copied into the device once, not into every stage's call
        target, valid = jax.device_put((target, valid))
    model = options.layout
    opts = dict(model=model, geometry=options.geometry, scale=options.scale)
    tol = dict(max_steps=options.max_steps, rtol=np.float32(options.rtol), atol=np.float32(options.atol))
    # the start puts the terms in the image's units (a scene's terms serve all its images)
    p, terms = in_lanes(start_batch, n, lanes, target, valid, terms, unit, whole=(np.asarray(coarse, np.int32),),
                        host=False, model=model, geometry=options.geometry, scale=options.scale)
    if initial is not None:
        p = np.array(initial, dt)
    pinned, values = options.pinned
    if pinned.any():            # the user's holds: the start takes their values, the solves never free them
        p = np.array(p)
        p[:, pinned] = values[pinned]
    # a least-squares fit takes what the standard errors need from its solver's last call on it
    at_solution = options.loss == "linear" and options.scale == "none"
    solved = solve_bounded(p, target, valid, terms, lanes=lanes, at_solution=at_solution, gradients=True, **opts,
                           **tol, pinned=pinned)
    grad, held = solved[-2:]
    bend = None
    if options.loss == "linear":
        p, cost, result, steps = solved[:4]
        weight = weights
    else:
        p, cost, result, steps, weight, bend = irls(solved[:4], target, valid, terms, loss=options.loss,
                                                    irls_steps=options.irls_steps, lanes=lanes, opts=opts, tol=tol,
                                                    held=held, pinned=pinned)
    ats = solved[4] if at_solution else [None] * n
    sols = _solutions(p, cost, result, steps, weight, ats, unit, target, terms, options, lanes, bend)
    if options.loss == "linear":
        _to_optimum(sols, grad, held, target, valid, terms, unit, options, lanes, at_solution, opts, tol)
    return sols


def _solutions(p, cost, result, steps, weight, ats, unit, target, terms, options: Options, lanes: Lanes, bend=None):
    """The :class:`Solution` s of solved fits: from their solver's last call where it will do
    (:func:`from_solver`), else from the Jacobian at their solutions (:func:`evaluated`; a robust
    fit's ``bend``, :func:`~pbrfit.fitting.robust.robust_bend`, makes its bread)."""
    dt = target.dtype
    sols = [from_solver(at, p[i], cost[i], result[i], steps[i], weight[i], unit[i], options)
            for i, at in enumerate(ats)]
    rest = np.array([i for i, sol in enumerate(sols) if sol is None], int)
    if len(rest):               # the Jacobian at their solutions, on the host in float64 or in float32 parts
        # at least a whole group of the batch's lanes (repeats of the last), so that no new program is compiled
        rest = np.concatenate([rest, np.full(max(0, lanes.size(len(p)) - len(rest)), rest[-1])])
        args = take_rows(rest, p.astype(dt), target, weight, terms, unit)
        bent = None if bend is None else np.asarray(bend)[rest]
        for i, sol in zip(rest, evaluated(*args, cost[rest], result[rest], steps[rest], options, lanes, bent)):
            sols[i] = sol
    return sols


#: A least-squares fit whose own Gauss-Newton model puts its optimum more than
#: :data:`SHORT_DISTANCE` standard errors away (:func:`~pbrfit.fitting.uncertainty.from_optimum`) and
#: a step of more than :data:`SHORT_STEP` in some parameter away stopped short of it: the solver
#: crept along a direction the images barely determine (a metal under an unknown exposure, whose
#: F0 and exposure trade almost exactly: F0 0.47 for copper's 0.95, 198 standard errors off)
#: and its tolerances stopped it. It is solved again from that step, at most :data:`RESTARTS`
#: times, and reported as not converged if still short; where solving again finds no lower
#: cost, its solution stands with a warning. (Rounding alone puts noise-free fits' distance near
#: sqrt(number of residuals), but their steps below 1e-4; 64x64 fits under 1 % noise reach 2-30
#: with steps of 1e-4 to 3e-3: the step's bound leaves most of them as they are.)
SHORT_DISTANCE, SHORT_STEP, RESTARTS = 5.0, 2e-3, 6


def _held_by_the_box(sol: Solution, grad, held, par, n_res: int):
    """The parameters of ``held`` that the box holds (its bound active): those whose
    Gauss-Newton step, taken with every parameter free, points out of the box. One whose step
    points in is held by the active set's rule alone (its gradient below ten times the free
    ones', which along a flat valley is rounding too), and counts in the distance to the
    optimum: copper under an unknown exposure stopped with its red F0 on its bound 1, 0.05 from
    the truth and 7 standard errors, and nothing said."""
    held = np.asarray(held, bool)
    if not held.any():
        return held
    step = from_optimum(sol.jtj, grad, np.zeros_like(held), sol.cost, n_res)[1]
    if step is None:
        return held
    p = np.asarray(sol.p)
    inward = ((p <= np.asarray(par.lo)) & (step > 0)) | ((p >= np.asarray(par.hi)) & (step < 0))
    return held & ~inward


def _to_optimum(sols, grad, held, target, valid, terms, unit, options: Options, lanes: Lanes, at_solution, opts,
                tol):
    """Solve again, from its Gauss-Newton step, each least-squares fit of ``sols`` that stopped
    short of its optimum (see :data:`SHORT_DISTANCE`), in place; one still short after
    :data:`RESTARTS` is marked :attr:`~pbrfit.result.Stop.SHORT_OF_OPTIMUM`, one where solving
    again found no lower cost keeps its solution with its distance in :attr:`Solution.short`
    (``opts`` and ``tol``: the solver's options, as :func:`solve_batch` gave them)."""
    par = options.parametrisation
    settled = np.zeros(len(sols), bool)       # the model's promise failed there: as close as the solver gets
    for restart in range(RESTARTS + 1):
        short, starts, promised, distances = [], [], [], []
        for i, sol in enumerate(sols):
            finite = np.all(np.isfinite(sol.jtj)) and (sol.meat is None or np.all(np.isfinite(sol.meat)))
            if sol.result != Stop.CONVERGED or settled[i] or not finite:
                continue        # (non-finite sums: to_result refuses it, NON_FINITE)
            n_res = np.count_nonzero(sol.weight)     # the channels fitted
            g = grad[i] * float(unit[i]) ** 2
            boxed = _held_by_the_box(sol, g, held[i], par, n_res) | options.pinned[0]
            dist, step, decrease = from_optimum(sol.jtj, g, boxed, sol.cost, n_res, meat=sol.meat)
            if dist is not None and dist > SHORT_DISTANCE and np.abs(step).max() > SHORT_STEP:
                short.append(i)
                starts.append(np.clip(sol.p + step, par.lo, par.hi))
                promised.append(decrease)     # g^T (J^T J)^-1 g
                distances.append(dist)
        if not short:
            return
        if restart == RESTARTS:
            for i in short:
                sols[i] = sols[i]._replace(result=int(Stop.SHORT_OF_OPTIMUM))
            return
        # at least a whole group of the batch's lanes (repeats of the last): no new program is compiled
        rows = np.array(short + [short[-1]] * max(0, lanes.size(len(sols)) - len(short)), int)
        starts = np.array(starts + [starts[-1]] * (len(rows) - len(short)))
        args = take_rows(rows, target, valid, terms)
        solved = solve_bounded(starts.astype(target.dtype), *args, lanes=lanes, at_solution=at_solution,
                               gradients=True, **opts, **tol, pinned=options.pinned[0])
        q, cost, result, more = solved[:4]
        ats = solved[4] if at_solution else [None] * len(rows)
        again = _solutions(q, cost, result, more, np.asarray(args[1]), ats, unit[rows], args[0], args[2], options,
                           lanes)
        for k, i in enumerate(short):
            # kept where it lowered the cost by a tenth of what the model promised (its decrease
            # g^T (J^T J)^-1 g); else the first solution stands, and says how far the model put the optimum
            if again[k].cost < sols[i].cost - 0.1 * promised[k]:
                sols[i] = again[k]._replace(steps=sols[i].steps + again[k].steps)
                grad[i], held[i] = solved[-2][k], solved[-1][k]
            else:
                settled[i] = True
                sols[i] = sols[i]._replace(short=distances[k])


def evaluated(p, target, weight, terms, unit, cost, result, steps, options: Options, lanes: Lanes,
              bend=None) -> list[Solution]:
    """The :class:`Solution` s of fits solved at ``p`` from the Jacobian of their weighted
    residuals there: multiplied out on the host in float64 (at most :data:`GRAM_WHOLE` samples),
    or summed in float32 parts on the device (float64 where they are not enough); ``target`` and
    ``weight`` ``(B, 3, N)``, as the device holds them. A robust fit's ``bend`` ``(B, N)``
    (:func:`~pbrfit.fitting.robust.robust_bend`, per pixel) gives each its bread."""
    n = len(p)
    opts = dict(model=options.layout, geometry=options.geometry, scale=options.scale)
    args = (p, target, weight, terms, unit)
    bends = np.zeros((n, target.shape[-1]), target.dtype) if bend is None else np.asarray(bend, target.dtype)
    # the parameters solved for, whose leverages the sandwich counts: not those held on a bound or by the user
    keep = np.concatenate([~options.held(p), np.ones((n, options.camera_scale.size), bool)], 1)
    if target.shape[-1] <= GRAM_WHOLE:
        k, r, jac, d_f0, d_diffuse = in_lanes(evaluate_batch, n, lanes, *args, **opts)
        jtj, meat, bread = zip(*[_grams(j, r[i], weight[i], bends[i], keep[i]) for i, j in enumerate(jac)])
    else:
        k, r, parts, meat_parts, bend_parts, d_f0, d_diffuse = in_lanes(evaluate_gram_batch, n, lanes, *args, bends,
                                                                        keep, **opts)
        jtj = [summed_gram(g) for g in parts]
        meat = [summed_gram(g) for g in meat_parts]
        bread = [g - summed_gram(b) for g, b in zip(jtj, bend_parts)]
        loose = np.array([i for i, g in enumerate(jtj) if not float32_enough(g)], int)
        if len(loose):
            jac = in_lanes(evaluate_batch, len(loose), lanes, *take_rows(loose, *args), **opts)[2]
            for i, j in zip(loose, jac):
                jtj[i], meat[i], bread[i] = _grams(j, r[i], weight[i], bends[i], keep[i])
    k = np.asarray(k, np.float64)
    return [_solution(p[i], k[i], np.asarray(r[i]), weight[i], jtj[i], cost[i], unit[i], result[i], steps[i],
                      (d_f0[i], d_diffuse[i]), options, meat=meat[i], bread=None if bend is None else bread[i])
            for i in range(n)]


def _grams(jac, residual, weight, bend, keep):
    """``J^T J``, the sandwich's middle sum ``sum_i w_i J_i^T J_i`` and its bread, ``J^T J``
    less ``sum_i bend_i (J_i^T r_i)(J_i^T r_i)^T / |r_i|^2`` over the samples (each a residual
    vector of three channels: :func:`~pbrfit.fitting.robust.robust_bend`), in float64, of a fit's
    Jacobian ``(3 N, Q)`` (rows channel by channel) of its weighted residuals, its unweighted
    residuals ``(N, 3)`` and weights ``(3, N)`` (:func:`~pbrfit.fitting.objective.sandwich_weights`: the leverages from
    the pseudo-inverse of ``J^T J``'s block of the parameters ``keep``, those solved for)."""
    r = (np.asarray(residual, np.float64).T * np.asarray(weight, np.float64)).reshape(-1)
    jtj = gram(jac)
    keep = np.asarray(keep, bool)
    leverage = leverages(jac, np.linalg.pinv(np.where(keep[:, None] & keep[None, :], jtj, 0.0), hermitian=True))
    meat = gram(jac, by=np.sqrt(sandwich_weights(r, leverage)))
    bend = np.asarray(bend, np.float64)
    if not bend.any():
        return jtj, meat, jtj
    n = len(bend)
    along = (np.asarray(jac, np.float64) * r[:, None]).reshape(3, n, -1).sum(0)     # (N, Q): J_i^T r_i
    norm2 = np.square(r).reshape(3, n).sum(0)
    with np.errstate(divide="ignore", invalid="ignore"):
        by = np.sqrt(np.where(norm2 > 0, bend / norm2, 0.0))
    return jtj, meat, jtj - gram(along, by=by)


def _solution(p, k, residual, weight, jtj, cost, unit, result, steps, d_shading, options: Options, *,
              meat=None, bread=None) -> Solution:
    """A :class:`Solution` of a fit's solver outputs: ``p`` clipped into the box, the cost (in
    units of the image's mean) in the image's units squared, the weights ``(3, N)`` as the
    device holds them transposed to ``(N, 3)``, in float64 and Python numbers."""
    par = options.parametrisation
    return Solution(np.clip(np.asarray(p, np.float64), par.lo, par.hi), k, residual, np.asarray(weight, np.float64).T,
                    jtj, float(cost) * float(unit) ** 2, int(result), int(steps), d_shading, meat=meat, bread=bread)


def from_solver(at: AtSolution | None, p, cost, result, steps, weight, unit, options: Options) -> Solution | None:
    """The :class:`Solution` of a least-squares fit (no camera scale) from its solver's
    :class:`~pbrfit.fitting.schedule.AtSolution`: its float32 ``J^T J`` (sums of 53 k samples'
    products agree with the host's float64 ones to 1e-5 of the diagonal; over 143 noisy 64x64
    fits the standard errors from it differ from the Jacobian's float64 products' by at most
    7e-5 of each under :func:`float32_enough`'s bound, 7e-4 above it) and its residuals divided
    by their weights ``(3, N)`` (a channel of weight 0 gets 0), so that no program runs after the solver's
    (one 256x256 fit 4-5 ms less). None where they will not do: the box clipped the solution,
    or ``J^T J`` is too ill-conditioned for float32 sums (:func:`float32_enough`)."""
    if at is None:
        return None
    jtj = np.asarray(at.jtj, np.float64)
    jtj = (jtj + jtj.T) / 2             # its float32 products need not be exactly symmetric
    if not float32_enough(jtj):
        return None
    w, u = np.asarray(weight), float(unit)
    with np.errstate(divide="ignore", invalid="ignore"):
        residual = np.where(w > 0, at.residual / w, 0).T * u
    meat = np.asarray(at.meat, np.float64)
    return _solution(p, np.ones(3), residual.astype(w.dtype), w, jtj * u ** 2, cost, u, result, steps,
                     (at.d_f0, at.d_diffuse), options, meat=(meat + meat.T) / 2 * u ** 4)


def to_result(sol: Solution, options: Options, *, n_clipped: int, seconds: float, incidence=None,
              n_seen: int | None = None, **extra) -> FitResult:
    """The :class:`~pbrfit.result.FitResult` of a :class:`Solution`: the material, its standard
    errors, correlations and warnings, the camera scale and how the solver stopped. With the
    samples' ``incidence``, an ``f82`` fit also warns of lights where its curve is unreliable;
    one where many of its pixels have a clipped channel (``n_clipped`` of them, against
    ``n_seen``, the pixels its samples stand for, clipped or not: unless given, ``n_clipped``
    and those with every channel fitted) says so
    (:func:`~pbrfit.fitting.diagnosis.clipped_caveat`). ``n_pixels`` counts the pixels with at
    least one channel fitted; the relative RMS residual and the standard errors count the
    channels fitted. A specular fit of a tinted
    dielectric's F0 says so too (:func:`~pbrfit.fitting.diagnosis.tint_caveat`)."""
    p = sol.p
    if not np.all(np.isfinite(p)):     # never passed off as an answer
        raise InputError(NON_FINITE)
    if options.hold:                    # the values held as given (the solver's are their float32 roundings)
        p = p.copy()
        for i, v in options.hold:
            p[i] = v
    used = sol.weight > 0                               # (M, 3): the channels fitted
    n_res = int(np.count_nonzero(used))
    pixels = any_channel(used)
    rms = float(np.sqrt(weighted_squares(sol.residual, used) / max(n_res, 1)))
    par = options.parametrisation
    pinned = options.pinned[0]
    held = options.held(p)
    stderr, correlations, warnings = standard_errors(options.layout, options.scale, p, sol.k, sol.jtj, sol.cost,
                                                     n_res, sol.d_shading, meat=sol.meat, held=held, bread=sol.bread,
                                                     pinned=pinned)
    exposure, white_balance = options.camera_scale.report(sol.k)
    caveat = f82_caveat(incidence, sol.weight) if options.fresnel == "f82" and incidence is not None else None
    caveat = () if caveat is None else (caveat,)
    if n_seen is None:      # the pixels with every channel fitted, and those with a channel clipped
        n_seen = int(np.count_nonzero(used[:, 0] & used[:, 1] & used[:, 2])) + n_clipped
    clipped = clipped_caveat(n_clipped, n_seen)
    material = par.material(p)
    tint = tint_caveat(material.f0, stderr["f0"]) if options.model == "specular" else None
    for found in (clipped, tint):
        if found is not None:
            caveat += (warning_text(found[0], **found[1]),)
    if sol.short is not None:
        caveat += (warning_text("short-of-optimum", distance=sol.short),)
    on_bounds = {name: ("lower" if v <= lo else "upper") for name, v, lo, h in zip(par.names, p, par.lo, held & ~pinned)
                 if h}
    return FitResult(
        material=material, geometry=options.geometry, stderr=stderr, rms=rms,
        converged=sol.result == Stop.CONVERGED, message=Stop(sol.result).message,
        iterations=sol.steps, seconds=seconds, n_pixels=int(pixels.sum()), n_clipped=n_clipped,
        loss=options.loss, exposure=exposure, white_balance=white_balance, correlations=correlations,
        warnings=tuple(warning_text(code, **details) for code, details in warnings) + caveat,
        on_bounds=on_bounds or None, held={par.names[i]: v for i, v in options.hold} or None,
        **extra)
