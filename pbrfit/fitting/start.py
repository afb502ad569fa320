"""The start of a fit, from the roughness profile, in closed form.

At a fixed roughness the render is linear in F0 and the diffuse colour
(:class:`~pbrfit.shading.ShadingTerms`), so for each roughness of a log-spaced grid the best
colours are a 2x2 least squares per channel; the best roughness is refined between its
neighbours. Without this start, the same solver from a common guess lands in wrong minima.
"""

from __future__ import annotations

import functools

import jax
import jax.numpy as jnp
import numpy as np

from ..brdf import DIELECTRIC_F0, diffuse_from_metallic, f0_from_metallic
from ..geometry import pixel_mean
from ..shading import schlick_radiance, specular_bases
from .options import CAMERA_SCALES, ROUGHNESS_MIN

__all__ = ["PROFILE_METALLIC", "PROFILE_ROUGHNESS", "coarse_start", "profile_start"]

#: The roughness values of the profile search, evenly spaced in log roughness.
PROFILE_ROUGHNESS = tuple(float(r) for r in np.geomspace(ROUGHNESS_MIN, 1.0, 24))
#: The metallic values tried when the profile's F0 and diffuse colour are mapped to albedo.
PROFILE_METALLIC = tuple(float(m) for m in np.linspace(0.0, 1.0, 21))


def profile_start(target, weight, terms, model, geometry, scale="none"):
    """A start for the solver from the roughness profile, in closed form (``target`` and
    ``weight`` ``(3, N)``: a weight per channel, each channel's sums over its own samples).

    At a fixed roughness the render is ``u A + F0 B + C`` per channel
    (:class:`~pbrfit.shading.ShadingTerms`), linear in ``u = diffuse (1 - F0) / pi`` and
    ``F0``: each of :data:`PROFILE_ROUGHNESS` gets its 2x2 weighted least squares per
    channel, the best one is refined by 9 more between its neighbours and a parabola in log
    roughness, and (metallic workflow) the F0 and diffuse colour found are matched by the
    best of :data:`PROFILE_METALLIC` and its albedo.

    Under an unknown camera ``scale`` the colours found are ``k`` times the material's: when
    ``k F0`` exceeds 1, F0 and ``u`` are divided by the largest of them before the diffuse
    colour is taken from ``u`` (whose ``1 - F0`` needs the material's F0), and the colours again by their
    largest when it exceeds 1 (so that no colour starts clipped at its bound, which would bend
    the others); each candidate is scored with its best ``k``, as the solver will (closed form)."""
    w2 = jnp.square(weight)
    n = target.shape[-1]
    a = pixel_mean(terms.diffuse_basis, n)
    dt = target.dtype
    free = scale != "none"

    def colours(r):
        b, c = (pixel_mean(x, n) for x in specular_bases(r, terms, geometry))
        y = target - c
        aa, ab, bb = jnp.sum(w2 * a * a, -1), jnp.sum(w2 * a * b, -1), jnp.sum(w2 * b * b, -1)
        ay, by = jnp.sum(w2 * a * y, -1), jnp.sum(w2 * b * y, -1)
        det = jnp.maximum(aa * bb - ab * ab, 1e-12 * aa * bb + 1e-30)
        f0 = (aa * by - ab * ay) / det
        u = jnp.maximum((bb * ay - ab * by) / det, 0.0)
        if free:
            # k F0 and k u are seen: scale both down first (kD = 1 - F0 needs F0 itself, not
            # k F0, which at k >> 1 exceeds 1 and sent the diffuse colour to its bound)
            f0 = jnp.maximum(f0, 0.0)
            s1 = jnp.where(jnp.max(f0) > 1.0, jnp.maximum(jnp.max(f0), jnp.pi * jnp.max(u)), 1.0)
            f0, u = f0 / s1, u / s1
            diffuse = jnp.pi * u / jnp.maximum(1.0 - jnp.clip(f0, 0.0, 1.0), 1e-3)
            s = jnp.maximum(1.0, jnp.maximum(jnp.max(diffuse), jnp.max(f0)))
            return jnp.clip(f0 / s, 0.0, 1.0), jnp.clip(diffuse / s, 0.0, 1.0), b, c
        f0 = jnp.clip(f0, 0.0, 1.0)
        diffuse = jnp.clip(jnp.pi * u / jnp.maximum(1.0 - f0, 1e-3), 0.0, 1.0)
        return f0, diffuse, b, c

    def cost(f0, diffuse, b, c):
        pred = schlick_radiance(f0, diffuse, a, b, c)
        if free:
            pred = CAMERA_SCALES[scale].best(pred, target, weight)[:, None] * pred
        return jnp.sum(w2 * jnp.square(pred - target))

    # the coarse profile, then a finer one between the best point's neighbours, then a parabola:
    # 24 + 9 + 1 evaluations, one roughness after another in one loop (one copy of the lobe in
    # the program: a third of the compilation of three; not vmapped: the terms of one roughness
    # stay in cache, measured about 3x faster on a batch)
    log_r = jnp.log(jnp.asarray(PROFILE_ROUGHNESS, dt))
    step = log_r[1] - log_r[0]
    n_coarse, n_fine = len(PROFILE_ROUGHNESS), 9
    offsets = step * jnp.linspace(-1.0, 1.0, n_fine, dtype=dt)

    def refined(costs):
        """The fine grid around the coarse profile's best, and the parabola's roughness."""
        fine = log_r[jnp.argmin(costs[:n_coarse])] + offsets
        fine_costs = costs[n_coarse:]
        j = jnp.clip(jnp.argmin(fine_costs), 1, n_fine - 2)
        c0, c1, c2 = fine_costs[j - 1], fine_costs[j], fine_costs[j + 1]
        curv = c0 - 2.0 * c1 + c2
        ok = (jnp.argmin(fine_costs) == j) & (curv > 0) & jnp.isfinite(curv)
        shift = jnp.where(ok, jnp.clip(0.5 * (c0 - c2) / jnp.where(ok, curv, 1.0), -1.0, 1.0), 0.0)
        return fine, jnp.clip(jnp.exp(fine[jnp.argmin(fine_costs)] + shift * step / 4.0), ROUGHNESS_MIN, 1.0)

    def evaluate(i, state):
        costs, _ = state
        fine, r_best = refined(costs)
        r = jnp.where(i < n_coarse, jnp.exp(log_r[jnp.minimum(i, n_coarse - 1)]),
                      jnp.where(i < n_coarse + n_fine, jnp.exp(fine[jnp.clip(i - n_coarse, 0, n_fine - 1)]), r_best))
        out = colours(r)
        value = cost(*out)
        k = jnp.minimum(i, n_coarse + n_fine - 1)
        costs = costs.at[k].set(jnp.where(i < n_coarse + n_fine, jnp.where(jnp.isfinite(value), value, jnp.inf),
                                          costs[k]))
        return costs, (r, *out)

    n_eval = n_coarse + n_fine
    zero = (jnp.zeros((), dt), jnp.zeros(3, dt), jnp.zeros(3, dt), jnp.zeros_like(a), jnp.zeros_like(a))
    _, (r, f0, diffuse, b, c) = jax.lax.fori_loop(0, n_eval + 1, evaluate, (jnp.full(n_eval, jnp.inf, dt), zero))
    if model == "specular":
        return jnp.concatenate([f0, diffuse, r[None]])
    if model == "specular-f82":          # Schlick's curve: a tint of 1
        return jnp.concatenate([f0, jnp.ones(3, dt), diffuse, r[None]])
    if model == "specular-conductor":    # Schlick's F0, halfway between the conductors it allows
        return jnp.concatenate([jnp.clip(f0, 0.0, 0.99), jnp.full(3, 0.5, dt), diffuse, r[None]])
    # albedo (1 - m) = diffuse and 0.04 (1 - m) + m albedo = F0: for each m, the albedo that
    # best satisfies both, ranked by the cost on the data.
    ms = jnp.asarray(PROFILE_METALLIC, dt)

    def albedo(m):
        return jnp.clip(((1.0 - m) * diffuse + m * (f0 - DIELECTRIC_F0 * (1.0 - m)))
                        / ((1.0 - m) ** 2 + m ** 2), 0.0, 1.0)

    def cost_m(m):
        al = albedo(m)
        return cost(f0_from_metallic(al, m), diffuse_from_metallic(al, m), b, c)

    m = ms[jnp.argmin(jax.vmap(cost_m)(ms))]
    return jnp.concatenate([albedo(m), m[None], r[None]])


@functools.partial(jax.jit, static_argnames=("model", "geometry", "scale"))
def coarse_start(target, weight, terms, coarse, *, model, geometry, scale="none"):
    """:func:`profile_start` on the ``coarse`` samples (pixels: all their rays)."""
    rays = terms.diffuse_basis.shape[-1] // target.shape[-1]
    sub = jax.tree_util.tree_map(lambda x: x[..., coarse], (target, weight))
    ray_idx = (coarse[:, None] * rays + jnp.arange(rays)).reshape(-1)
    return profile_start(*sub, jax.tree_util.tree_map(lambda x: x[..., ray_idx], terms), model, geometry, scale)
