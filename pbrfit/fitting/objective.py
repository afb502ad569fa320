"""The objective of a fit: residuals ``weight * (k * render(p) - image)`` at the samples,
their Jacobian and their normal equations (what the solver's steps solve).

The render comes from the samples' :class:`~pbrfit.shading.ShadingTerms` (one pass of the GGX
lobe per evaluation, two for a Jacobian), and the camera scale ``k`` is solved in closed form
inside (:meth:`~pbrfit.fitting.options.CameraScale.best`, variable projection), so the solver
only sees the material's parameters. ``target`` is ``(3, N)``: the sample axis last, as in the
shading terms, and so is ``weight`` (per channel: a clipped channel's 0, the pixel's others
kept). Supersampled terms hold ``S`` rays per pixel (``(..., N * S)``): the render of a
pixel is their mean (:func:`~pbrfit.geometry.pixel_mean`).
"""

from __future__ import annotations

import functools

import jax
import jax.numpy as jnp

from ..geometry import pixel_mean
from ..shading import radiance_from_terms, schlick_radiance, specular_bases
from .options import CAMERA_SCALES, PARAMETRISATIONS

__all__ = ["GRAM_CHUNK", "GRAM_PART", "SUMS_CHUNK", "evaluate", "evaluate_gram", "meat_in_one_pass", "middle_sum",
           "normal_equations", "predict", "residuals", "sandwich_weights", "scaled_residuals", "shading_jacobians",
           "small_inverse", "spd_solve"]

#: At most this many samples per part of :func:`normal_equations`, so that a dense set's
#: Jacobian is never written and read whole: on 1.57 M samples parts of 2^14, 2^16, 2^18 and
#: all of them took 80, 63, 41 and 146 ms when this was first chosen; with today's products
#: and the residuals returned, a pass over 1.57 M samples takes 29-32 ms in parts of at most
#: 2^16 (49 k: their 5 x 3 x 49 k tangents, 2.9 MB, stay in the cache while the Gram's 20
#: products read them) and 28-48 ms (median 33) in parts of 2^18 (four interleaved pairs).
GRAM_CHUNK = 1 << 16
#: At most this many samples per part of :func:`normal_equations` from the render's structure
#: (:func:`_sums_of_bases`), which holds no Jacobian: each part is one trip of a loop whose
#: residuals and sums it carries, and fewer, larger parts pay (the solver of a 512x512
#: three-light fit, 205 k samples, 76-85 ms in four parts of 2^16, 32-34 ms in one; of a
#: 1024x1024 one-light fit, 823 k samples, 109-130 ms in parts of 2^16, 78-97 ms in four, 124-137
#: ms in one; a dense set's fit within noise; AMD EPYC, 2 cores, interleaved runs).
SUMS_CHUNK = 1 << 18
#: Samples per part of :func:`evaluate_gram` (a part's float32 Jacobian, 7 x 3 x 4096, is 0.3 MB).
#: With each part's product by XLA's dot, a dense set's evaluation took 37-44 ms in parts of 2^12
#: and 46-53 in parts of 2^16 on an AMD EPYC, 172 ms on an Intel Xeon; with the products column by
#: column (:func:`_gram`) 84-87 ms on the Intel Xeon (76-97 ms in parts of 2^16).
GRAM_PART = 1 << 12


def predict(p, terms, model, geometry, n_pixels=None):
    """The render ``(3, N)`` of parameter vector ``p`` at the samples of ``terms`` (``model``
    a key of :data:`~pbrfit.fitting.options.PARAMETRISATIONS`), averaged over each of
    ``n_pixels`` pixels' rays when given."""
    par = PARAMETRISATIONS[model]
    f0, diffuse, roughness = par.shading(p)
    pred = radiance_from_terms(terms, f0, diffuse, roughness, par.fresnel_params(p), geometry=geometry,
                               fresnel_kind=par.fresnel)
    return pred if n_pixels is None else pixel_mean(pred, n_pixels)


def residuals(p, args, model, geometry, scale="none"):
    """What the solver minimises: ``weight * (k * render - target)`` ``(3, N)``, ``args`` being
    ``(target, weight, terms)`` (``target`` and ``weight`` ``(3, N)``: a weight per channel)."""
    target, weight, terms = args
    pred = predict(p, terms, model, geometry, target.shape[-1])
    return weight * (CAMERA_SCALES[scale].best(pred, target, weight)[:, None] * pred - target)


def normal_equations(q, args, model, geometry, scale="none", chunk=None, meat=False, keep=None):
    """``J^T J``, ``J^T r`` and ``r`` of :func:`residuals` at ``q`` (``J`` its Jacobian in
    ``q``, by forward differentiation: ``P`` tangents in one pass, whose primal is ``r``),
    without the Jacobian ever held whole: the samples are halved until a part holds at most
    ``chunk`` (or is odd; :data:`GRAM_CHUNK` unless given), and each part's ``(P, 3, part)``
    Jacobian multiplied out in turn. A fitted camera scale couples all samples (its closed form
    sums over them): with one, the samples are taken together. Under Schlick's Fresnel, the sums
    come from the render's own structure instead (:func:`_sums_of_bases`,
    in parts of :data:`SUMS_CHUNK` unless given). With ``meat``, also the middle of the sandwich
    covariance (:func:`pbrfit.fitting.uncertainty.standard_errors`): ``sum_i w_i J_i^T J_i`` over
    the residuals ``i``, ``w_i`` from :func:`sandwich_weights`, whose leverages need ``(J^T J)^-1``
    at ``q``: given (an array), or ``True``: from the same pass where the samples are one part
    (:func:`meat_in_one_pass`; the render's terms made once, the sums taken twice), else from a
    second pass over the parts; its inverse of the parameters ``keep`` (``(P,)`` bool: those the
    fit solves for; all when None), the others held (:func:`small_inverse`)."""
    structured, count, size, part = _layout(args, model, scale, chunk)
    if meat is True and count > 1:
        jtj, jtr, r = normal_equations(q, args, model, geometry, scale, chunk)
        return jtj, jtr, r, normal_equations(q, args, model, geometry, scale, chunk,
                                             meat=small_inverse(jtj, keep))[3]
    inverse = None if meat is False else meat       # True: each part's own J^T J's inverse
    basis = jnp.eye(q.shape[0], dtype=q.dtype)

    def part_sums(c, acc):
        a = part(c)
        if structured:
            jtj, jtr, r, *more = _sums_of_bases(q, a, model, geometry, inverse, scale, keep)
        else:
            r, jt = jax.vmap(lambda e: jax.jvp(lambda y: residuals(y, a, model, geometry, scale), (q,), (e,)),
                             out_axes=(None, 0))(basis)
            jtj, jtr = _gram(jt), jnp.stack([jnp.sum(jt[i] * r) for i in range(len(jt))])
            more = [] if inverse is None else [middle_sum(r, jt, small_inverse(jtj, keep) if inverse is True
                                                          else inverse)]
        return (acc[0] + jtj, acc[1] + jtr, jax.lax.dynamic_update_slice_in_dim(acc[2], r, c * size, axis=1),
                *(x + m for x, m in zip(acc[3:], more)))

    square = jnp.zeros((q.shape[0],) * 2, q.dtype)
    zero = (square, jnp.zeros(q.shape[0], q.dtype), jnp.zeros_like(args[0])) + (() if inverse is None else (square,))
    return jax.lax.fori_loop(0, count, part_sums, zero) if count > 1 else part_sums(0, zero)


def _layout(args, model, scale, chunk=None):
    """Whether :func:`normal_equations` sums the render's bases, and its :func:`_parts`."""
    structured = PARAMETRISATIONS[model].fresnel == "schlick"
    if chunk is None:
        chunk = SUMS_CHUNK if structured else GRAM_CHUNK
    return (structured, *_parts(args, chunk if scale == "none" else args[0].shape[-1]))


def meat_in_one_pass(args, model, scale="none") -> bool:
    """Whether :func:`normal_equations` with ``meat=True`` takes the sandwich's middle sum from
    its one pass over the samples of ``args`` (they are one part), not from a second."""
    return _layout(args, model, scale)[1] == 1


def sandwich_weights(r, leverage):
    """The weights of the sandwich's middle sum (HC3): each residual's square divided by ``(1 -
    h)^2``, ``h`` its leverage ``J_i (J^T J)^-1 J_i^T`` (clipped to [0, 0.99]). A sample that
    alone decides a parameter (a pixel of a sharp highlight) leaves a small residual by deciding
    it: over 40 renders of gold at roughness 0.05-0.2 (64x64, noise 3 % of each pixel) the rms
    of roughness error / standard error was 1.65-2.9 by the squares alone, 0.95-1.22 so weighted
    (and 1.06 -> 1.00 at roughness 0.35, where no pixel decides much)."""
    return (r / (1.0 - leverage.clip(0.0, 0.99))) ** 2          # (NumPy or JAX arrays: the host's and the device's)


def middle_sum(r, jt, inverse):
    """The sandwich's middle sum ``sum_i w_i J_i^T J_i`` of the residuals ``r`` and their
    tangents ``jt`` (``(P, ...)``, one per parameter: a ``jvp``'s primal and tangents, in that
    order), each residual's leverage ``J_i (J^T J)^-1 J_i^T`` from ``inverse``
    (:func:`sandwich_weights`), summed as :func:`_gram` sums."""
    return _gram(jt * jnp.sqrt(sandwich_weights(r, jnp.einsum("p...,pq,q...->...", jt, inverse, jt))))


def _sums_of_bases(q, args, model, geometry, inverse=None, scale="none", keep=None):
    """``J^T J``, ``J^T r`` and ``r`` of :func:`residuals` (Schlick's Fresnel) from the
    structure of the render ``u A + F0 B(roughness) + C(roughness)`` per channel
    (:class:`~pbrfit.shading.ShadingTerms`, ``u = diffuse (1 - F0) / pi``): each channel's row
    of the Jacobian is ``A du/dq + B dF0/dq + (F0 dB/dr + dC/dr) dr/dq``, three sample vectors
    times three small ``(P,)`` ones, so that ``J^T J`` and ``J^T r`` are nine sums over the
    samples per channel (the products of the three vectors and the residuals) put together on
    the small side, not one tangent per parameter and twenty products of them. A 256x256 fit's
    solver 20 -> 12 ms (its four steps, interleaved runs); the same sums as the tangents' to
    float32 rounding. Given ``inverse`` (``(J^T J)^-1``, or True: that of these sums), also
    the sandwich's middle sum: the same nine sums per channel, each sample's products weighted by
    :func:`sandwich_weights` (its leverage a quadratic form of the three vectors, ``coef (J^T
    J)^-1 coef^T`` per channel).

    A camera scale ``k`` (``scale``, solved in closed form: :meth:`~pbrfit.fitting.options.CameraScale.best`)
    adds a fourth vector, the weighted render ``w pred``: the residual ``w (k pred - target)``
    moves with ``k dpred/dq + pred dk/dq``, and ``dk/dq`` is the closed form's own derivative,
    made of the sums of the three vectors with ``w pred`` and ``w target``. The residuals are
    taken after ``k``, so that ``J^T r`` sums them as they are (not ``k J^T (w pred) - J^T (w
    target)``, whose float32 difference near the optimum is rounding). The sandwich's middle sum is
    asked for without a camera scale only (a fit with one takes its standard errors from the
    Jacobian with ``log k`` explicit: :func:`evaluate`), and with one it is not to be trusted:
    its leverages invert a ``J^T J`` that the scale leaves near singular."""
    target, weight, terms = args
    n = target.shape[-1]
    par = PARAMETRISATIONS[model]
    f0, diffuse, roughness = par.shading(q)
    d_f0, d_diffuse, d_roughness = jax.jacfwd(par.shading)(q)             # (3, P), (3, P), (P,)
    (b, c), (db, dc) = jax.jvp(lambda r: specular_bases(r, terms, geometry), (roughness,),
                               (jnp.ones_like(roughness),))
    a, b, c, db, dc = (pixel_mean(x, n) for x in (terms.diffuse_basis, b, c, db, dc))
    rows = (weight * a, weight * b, weight * (f0[:, None] * db + dc))    # each (3, N)
    coef = jnp.stack(((d_diffuse * (1.0 - f0)[:, None] - diffuse[:, None] * d_f0) / jnp.pi, d_f0,
                      jnp.broadcast_to(d_roughness, d_f0.shape)))       # (3 vectors, 3 channels, P)
    if scale == "none":
        r = weight * (schlick_radiance(f0, diffuse, a, b, c) - target)
    else:
        wp, wt = weight * schlick_radiance(f0, diffuse, a, b, c), weight * target
        k, dk = _scale_and_derivative(scale, wp, wt, rows, coef)
        r = k[:, None] * wp - wt
        rows, coef = rows + (wp,), jnp.concatenate([k[None, :, None] * coef, dk[None]])
    m = len(rows)

    def gram(by=None):      # the sum over the samples of J_i^T J_i, each sample's products times ``by``
        w = rows if by is None else [x * by for x in rows]
        sums = {(i, j): jnp.sum(w[i] * rows[j], -1) for i in range(m) for j in range(i, m)}
        s = jnp.stack([jnp.stack([sums[min(i, j), max(i, j)] for j in range(m)]) for i in range(m)])   # (m, m, 3)
        # the small side as broadcast products (a dot of such small arrays is a kernel of its own)
        return jnp.sum(s[:, :, :, None, None] * coef[:, None, :, :, None] * coef[None, :, :, None, :], (0, 1, 2))

    sr = jnp.stack([jnp.sum(x * r, -1) for x in rows])                                           # (m, 3)
    out = (gram(), jnp.sum(sr[:, :, None] * coef, (0, 1)), r)
    if inverse is None:
        return out
    inverse = small_inverse(out[0], keep) if inverse is True else inverse
    g = jnp.sum(coef[:, None, :, :, None] * inverse[None, None, None] * coef[None, :, :, None, :], (3, 4))  # (m, m, 3)
    leverage = sum(g[v, w][:, None] * rows[v] * rows[w] for v in range(m) for w in range(m))
    return out + (gram(sandwich_weights(r, leverage)),)


def _scale_and_derivative(scale, wp, wt, rows, coef):
    """The camera scale ``k`` ``(3,)`` of :meth:`~pbrfit.fitting.options.CameraScale.best`
    (``sum w^2 pred target / sum w^2 pred^2``, over every channel for an exposure, per channel
    for a white balance) from the weighted render ``wp`` and target ``wt`` ``(3, N)``, and its
    derivative ``(3, P)`` in the parameters, whose render moves by ``sum_v rows_v coef_v``."""
    k = CAMERA_SCALES[scale].best(wp, wt, jnp.ones((), wp.dtype))        # (the weights are in wp, wt)
    den = jnp.sum(wp * wp, -1)                                                                # (3,)
    d_num = sum(jnp.sum(x * wt, -1)[:, None] * cv for x, cv in zip(rows, coef))           # (3, P)
    d_den = 2.0 * sum(jnp.sum(x * wp, -1)[:, None] * cv for x, cv in zip(rows, coef))
    if scale == "exposure":         # one k of the sums over every channel
        d_num, d_den, den = jnp.sum(d_num, 0), jnp.sum(d_den, 0), jnp.sum(den)
    den = jnp.maximum(den, 1e-30)
    return k, jnp.broadcast_to((d_num - k[:, None] * d_den) / den[..., None], (3, d_num.shape[-1]))


def _gram(jt):
    """``J^T J`` of the tangents ``jt`` (``(P, ...)``: one per parameter), summed column by
    column: XLA's CPU dot of the tangents by their transpose compiles 0.23 s faster but runs
    10-20 % slower on a single fit's samples and 50 % slower on a dense set's parts (22 -> 37 ms)."""
    cols = range(len(jt))
    sums = {(i, k): jnp.sum(jt[i] * jt[k]) for i in cols for k in cols if i <= k}
    return jnp.stack([jnp.stack([sums[min(i, k), max(i, k)] for k in cols]) for i in cols])


def _parts(args, chunk):
    """``(count, size, part)``: the samples of ``args`` (``target``, ``weight``, ``terms``)
    halved until a part holds at most ``chunk`` (or is odd), and ``part(c)`` the ``c``-th part's
    ``args`` (a supersampled pixel's rays with it), for :func:`normal_equations` and
    :func:`evaluate_gram` to multiply out a part of the Jacobian at a time."""
    target, weight, terms = args
    n = target.shape[-1]
    rays = jax.tree_util.tree_leaves(terms)[0].shape[-1] // n
    size = n
    while size > chunk and size % 2 == 0:
        size //= 2

    def part(c):
        def cut(x, s=1):
            return jax.lax.dynamic_slice_in_dim(x, c * size * s, size * s, axis=x.ndim - 1)
        return cut(target), cut(weight), jax.tree_util.tree_map(lambda x: cut(x, rays), terms)
    return n // size, size, part


def spd_solve(a, b):
    """``x`` with ``a x = b`` for a small symmetric positive definite ``a`` (``(n, n)``; ``b``
    ``(n,)`` or ``(n, k)``), by Gauss-Jordan elimination on its diagonal pivots (stable without
    pivoting for such a matrix: each pivot is a diagonal entry of a positive definite Schur
    complement, floored at 1e-30), written as whole-array steps rather than LAPACK's: a batched
    LAPACK call on CPU devices that share a thread pool can hang (see
    :func:`pbrfit.fitting.solver.householder`). A Cholesky written out entry by entry cost the
    solver's program 22 of its 110 kernels, each compiled on its own; the elimination's ``n``
    steps are one loop's body, compiled once (unrolled, they were 0.1 s of the solver program's
    0.5 s compilation, 0.2 s of 0.9 s with the sandwich's inverse too). The fit's damped steps
    (:class:`pbrfit.fitting.solver.NormalDampedNewton`), the maps' and :func:`small_inverse` solve with it."""
    n = a.shape[0]
    m = jnp.concatenate([a, b[:, None] if b.ndim == 1 else b], axis=1)
    def eliminate(j, m):    # column j: its pivot row divided out, the row's multiples taken from the others
        row = jax.lax.dynamic_index_in_dim(m, j, 0, keepdims=False)
        pivot = row / jnp.maximum(jax.lax.dynamic_index_in_dim(row, j, 0, keepdims=False), 1e-30)
        col = jax.lax.dynamic_index_in_dim(m, j, 1, keepdims=True)
        return jnp.where(jnp.arange(n)[:, None] == j, pivot[None, :], m - col * pivot[None, :])

    m = jax.lax.fori_loop(0, n, eliminate, m)
    return m[:, n] if b.ndim == 1 else m[:, n:]


def small_inverse(jtj, keep=None):
    """``(J^T J)^-1`` of a small ``J^T J`` (float32 sums will do: it weighs the leverages of
    :func:`sandwich_weights`), equilibrated and regularised by 1e-6 of its unit diagonal, by
    :func:`spd_solve`; a column of zeros (a parameter the images do not see) gets zeros, and so
    do the parameters not in ``keep`` (``(P,)`` bool: those held; the inverse is of the rest's
    block). A held parameter takes no part in a residual's leverage: counted, it raised the
    leverages of the pixels that decide it, and the standard errors of the rest with them (a
    sharp highlight's roughness held, the others' errors 2 times their scatter)."""
    if keep is not None:
        jtj = jnp.where(keep[:, None] & keep[None, :], jtj, 0)
    seen = jnp.diagonal(jtj) > 0
    d = jnp.sqrt(jnp.maximum(jnp.diagonal(jtj), 1e-30))
    eye = jnp.eye(jtj.shape[0], dtype=jtj.dtype)
    inv = spd_solve(jtj / d[:, None] / d[None, :] + 1e-6 * eye, eye) / d[:, None] / d[None, :]
    return jnp.where(seen[:, None] & seen[None, :], inv, 0)


@functools.partial(jax.jit, static_argnames=("model", "geometry", "scale"))
def scaled_residuals(p, target, weight, terms, *, model, geometry, scale):
    """Camera scale and unweighted residuals ``k * render - image`` (what IRLS reweights)."""
    pred = predict(p, terms, model, geometry, target.shape[-1])
    k = CAMERA_SCALES[scale].best(pred, target, weight)
    return k, k[:, None] * pred - target


def _explicit(p, logk, target, weight, terms, model, geometry):
    """The weighted residuals ``(3, N)`` with the camera scale an explicit parameter ``log k``
    (no closed form: what the covariance differentiates; ``logk`` empty when none is fitted)."""
    kk = jnp.ones(3, p.dtype) if logk.shape[0] == 0 else jnp.broadcast_to(jnp.exp(logk), (3,))
    return weight * (kk[:, None] * predict(p, terms, model, geometry, target.shape[-1]) - target)


def shading_jacobians(p, model):
    """The Jacobians ``(3, P)`` of F0 and of the diffuse colour in the parameters ``p`` (what
    their standard errors are made from)."""
    return jax.jacfwd(lambda pp: PARAMETRISATIONS[model].shading(pp)[:2])(p)


def _at_solution(p, target, weight, terms, model, geometry, scale):
    """:func:`scaled_residuals`, ``q = (p, log k)`` (where the covariance is taken) and the
    Jacobians of F0 and the diffuse colour in the parameters (each ``(3, P)``)."""
    k, r = scaled_residuals(p, target, weight, terms, model=model, geometry=geometry, scale=scale)
    q = jnp.concatenate([p, jnp.log(jnp.maximum(k[:CAMERA_SCALES[scale].size], 1e-30))])
    return k, r, q, *shading_jacobians(p, model)


@functools.partial(jax.jit, static_argnames=("model", "geometry", "scale"))
def evaluate(p, target, weight, terms, unit, *, model, geometry, scale):
    """:func:`scaled_residuals`, the Jacobian of the weighted residuals in the physical
    parameters plus ``log k`` (what the covariance needs; ``(3 N, Q)``, for the host to multiply
    out in float64), and those of F0 and the diffuse colour in the parameters (for their standard
    errors). The residuals, transposed to ``(N, 3)``, and the Jacobian are multiplied by
    ``unit``: in the image's units when the targets and terms were divided by it."""
    k, r, q, d_f0, d_diffuse = _at_solution(p, target, weight, terms, model, geometry, scale)
    n_p = p.shape[0]
    jac = jax.jacfwd(lambda y: _explicit(y[:n_p], y[n_p:], target, weight, terms, model, geometry).reshape(-1))(q)
    return k, r.T * unit, jac * unit, d_f0, d_diffuse


@functools.partial(jax.jit, static_argnames=("model", "geometry", "scale"))
def evaluate_gram(p, target, weight, terms, unit, bend, keep, *, model, geometry, scale):
    """:func:`evaluate` with ``J^T J`` in parts instead of the Jacobian, for sets of many
    samples: ``(C, Q, Q)``, one float32 ``J^T J`` for each part of :data:`GRAM_PART` samples
    (each part's tangents summed column by column by :func:`_gram` as they are made),
    times ``unit^2``, and as many of the sandwich's middle sum (times ``unit^4``; its leverages
    from the inverse of their float32 sum, in a second pass) and of what a robust loss's bread
    lacks, ``sum_i bend_i (J_i^T r_i)(J_i^T r_i)^T / |r_i|^2`` over the samples ``i`` (``bend``
    ``(N,)``: :func:`pbrfit.fitting.robust.robust_bend`, 0 for least squares; times ``unit^2``;
    the leverages of the parameters ``keep``, ``(Q,)`` bool, the others held: :func:`small_inverse`),
    for the host to sum in float64 (:func:`pbrfit.fitting.uncertainty.summed_gram`). A dense
    set's whole Jacobian (113 MB) was written, copied and multiplied out on the host: 0.1 s of
    its 0.5 s fit. Float32 products
    are enough where ``J^T J`` is well conditioned; where it is not, the host asks
    :func:`evaluate` instead (:func:`pbrfit.fitting.uncertainty.float32_enough`). A single
    image takes :func:`evaluate`: its Jacobian and the host's product cost less (1.7 + 1.5 ms
    against 4.7 ms for one product of 160 k rows on the device), and the loop over parts costs
    0.15 s more compilation."""
    k, r, q, d_f0, d_diffuse = _at_solution(p, target, weight, terms, model, geometry, scale)
    n_p = p.shape[0]
    count, size, part = _parts((target, weight, terms), GRAM_PART)
    basis = jnp.eye(q.shape[0], dtype=q.dtype)

    def tangents(c):
        a = part(c)
        return jax.vmap(lambda e: jax.jvp(lambda y: _explicit(y[:n_p], y[n_p:], *a, model, geometry), (q,), (e,)),
                        out_axes=(None, 0))(basis)

    gram = jax.lax.map(lambda c: _gram(tangents(c)[1]), jnp.arange(count))
    inverse = small_inverse(jnp.sum(gram, 0), keep)

    def second(c):      # the leverages need the whole J^T J's inverse: a second pass over the parts
        r_c, jt = tangents(c)
        along = jnp.sum(jt * r_c, axis=1)                         # (Q, part): each sample's J_i^T r_i
        norm2 = jnp.sum(jnp.square(r_c), axis=0)
        by = jax.lax.dynamic_slice_in_dim(bend, c * size, size) / jnp.where(norm2 > 0, norm2, 1)
        return middle_sum(r_c, jt, inverse), _gram(along * jnp.sqrt(by))

    meat, bent = jax.lax.map(second, jnp.arange(count))
    return (k, r.T * unit, gram * jnp.square(unit), meat * jnp.square(jnp.square(unit)), bent * jnp.square(unit),
            d_f0, d_diffuse)
