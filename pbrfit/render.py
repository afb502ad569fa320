"""The point-light rendering equation on a sphere seen by an orthographic camera.

    Lo(p, v) = sum over lights of (kD albedo / pi + D F G / (4 (n.v)(n.l))) * radiance * max(n.l, 0)

exactly the lecture's loop (``light += (diffuse + specular) * radiance * NdotL``); the BRDF
terms are in :mod:`pbrfit.brdf`. Output is linear radiance, shape ``(height, width, 3)``, row 0
at the top of the image; pixels off the sphere are 0.
"""

from __future__ import annotations

import functools
from typing import NamedTuple

import jax
import jax.numpy as jnp
import numpy as np

from .brdf import (GEOMETRIES, alpha_from_roughness, brdf, cook_torrance_lobe, geometry_smith,
                   ndf_ggx, schlick_weight)
from .errors import InputError
from .material import Material
from .programs import kept
from .scene import Scene

__all__ = ["Incidence", "LightArrays", "PixelGeometry", "ShadingTerms", "incidence",
           "light_arrays", "outgoing_radiance", "pixel_geometry", "radiance_from_terms", "render",
           "shade", "shading_terms", "specular_bases"]


class PixelGeometry(NamedTuple):
    """Where each pixel's camera ray meets the sphere: unit ``normal`` and ``position``
    (``(H, W, 3)`` float32, world units) and ``mask`` (``(H, W)`` bool, True on the sphere)."""

    normal: np.ndarray
    position: np.ndarray
    mask: np.ndarray


class LightArrays(NamedTuple):
    """A scene's lights as arrays, so new light values never recompile: ``vector`` is a point
    light's position or a directional light's unit direction (``(L, 3)``), ``power`` is
    ``color * intensity`` or ``color * irradiance`` (``(L, 3)``), ``is_point`` is 1 or 0 (``(L,)``)."""

    vector: np.ndarray
    power: np.ndarray
    is_point: np.ndarray


def pixel_geometry(scene: Scene, dtype=np.float32) -> PixelGeometry:
    """Intersect the orthographic camera rays with the sphere (computed in float64, returned
    as ``dtype``)."""
    cam, sph = scene.camera, scene.sphere
    s = cam.pixel_size
    x = (np.arange(cam.width) + 0.5 - cam.width / 2) * s
    y = (cam.height / 2 - np.arange(cam.height) - 0.5) * s
    xx, yy = np.meshgrid(x, y)
    cx, cy, cz = sph.center
    dx, dy = (xx - cx) / sph.radius, (yy - cy) / sph.radius
    r2 = dx * dx + dy * dy
    mask = r2 < 1.0
    dz = np.sqrt(np.clip(1.0 - r2, 0.0, None))
    normal = np.where(mask[..., None], np.stack([dx, dy, dz], -1), np.array([0.0, 0.0, 1.0]))
    position = np.array(sph.center) + sph.radius * normal
    return PixelGeometry(normal.astype(dtype), position.astype(dtype), mask)


def light_arrays(scene: Scene) -> LightArrays:
    """The scene's lights packed as :class:`LightArrays` (float32). The camera's exposure is
    folded into ``power`` (the image records ``2**exposure`` times the radiance, and radiance
    is linear in every light's power)."""
    vector = [l.position if l.type == "point" else l.direction for l in scene.lights]
    gain = 2.0 ** scene.camera.exposure
    return LightArrays(np.asarray(vector, np.float32),
                       (np.asarray([l.power for l in scene.lights]) * gain).astype(np.float32),
                       np.asarray([l.type == "point" for l in scene.lights], np.float32))


def _safe_normalize(x):
    return x / jnp.sqrt(jnp.maximum(jnp.sum(x * x, -1, keepdims=True), 1e-24))


class Incidence(NamedTuple):
    """Everything about the light paths that does not depend on the material, per surface
    point and light (shape ``(..., L)``): the clamped cosines ``n_dot_v``, ``n_dot_l``,
    ``n_dot_h``, ``h_dot_v`` and the incoming ``radiance`` (``(..., L, 3)``)."""

    n_dot_v: jax.Array
    n_dot_l: jax.Array
    n_dot_h: jax.Array
    h_dot_v: jax.Array
    radiance: jax.Array


@jax.jit
def incidence(normal, position, lights: LightArrays) -> Incidence:
    """Directions and radiance of every light at surface points ``(..., 3)``.

    The view direction is ``(0, 0, 1)``; a point light's radiance is
    ``color * intensity / d^2``, a directional light's ``color * irradiance``.
    """
    n = normal[..., None, :]                                     # (..., 1, 3)
    to_light = jnp.where(lights.is_point[:, None] > 0,
                         lights.vector - position[..., None, :],  # point: towards its position
                         lights.vector)                           # directional: its direction
    d2 = jnp.sum(to_light * to_light, -1)                        # (..., L)
    l = _safe_normalize(to_light)
    radiance = lights.power * jnp.where(lights.is_point > 0, 1.0 / d2, 1.0)[..., None]
    v = jnp.array([0.0, 0.0, 1.0], dtype=l.dtype)
    h = _safe_normalize(v + l)
    return Incidence(n_dot_v=jnp.broadcast_to(jnp.clip(n[..., 2], 0.0, 1.0), d2.shape),
                     n_dot_l=jnp.clip(jnp.sum(n * l, -1), 0.0, 1.0),
                     n_dot_h=jnp.clip(jnp.sum(n * h, -1), 0.0, 1.0),
                     h_dot_v=jnp.clip(h[..., 2], 0.0, 1.0),
                     radiance=radiance)


def outgoing_radiance(inc: Incidence, f0, diffuse, roughness, geometry="schlick-ggx"):
    """The lecture's light loop: ``Lo = sum_lights f_r * radiance * max(n.l, 0)``.

    ``f0`` and ``diffuse`` are linear RGB ``(3,)``, ``roughness`` a scalar. Returns ``(..., 3)``.
    """
    f_r = brdf(inc.n_dot_v, inc.n_dot_l, inc.n_dot_h, inc.h_dot_v, f0, diffuse, roughness,
               geometry)
    return jnp.sum(f_r * inc.radiance * inc.n_dot_l[..., None], axis=-2)


class ShadingTerms(NamedTuple):
    """The light loop rearranged for fitting. Because Schlick's ``F = F0 (1 - w) + w`` with
    ``w = (1 - h.v)^5`` is linear in ``F0``, the lecture's sum over lights is, per channel,

        Lo = diffuse (1 - F0) / pi * A  +  F0 * B(roughness)  +  C(roughness)

    with ``E = radiance * n.l`` and ``lobe = D G / (4 (n.v)(n.l))`` per light,
    ``A = sum E (1 - w)``, ``B = sum E lobe (1 - w)`` and ``C = sum E lobe w`` -- the same
    value as :func:`outgoing_radiance`, term for term. ``A`` does not depend on the material
    at all and ``B``, ``C`` only on the roughness, so a fit computes them once per roughness
    instead of once per parameter.

    The sample axis (``N`` surface points) is *last*, so that the CPU's vector units run along
    it: cosines and ``w`` are ``(L, N)``, ``E`` is ``(3, L, N)`` and ``A`` is ``(3, N)``."""

    irradiance: jax.Array      # E, (3, L, N)
    schlick: jax.Array         # w, (L, N)
    n_dot_v: jax.Array
    n_dot_l: jax.Array
    n_dot_h: jax.Array
    diffuse_basis: jax.Array   # A, (3, N)


def _sum_lights(x):
    """``sum(x, axis=1)`` over the lights of ``(3, L, N)``, unrolled: XLA's CPU reduction over
    a short middle axis is ~50x slower than these vectorised additions along ``N``."""
    return functools.reduce(jnp.add, [x[:, i] for i in range(x.shape[1])])


@jax.jit
def shading_terms(inc: Incidence) -> ShadingTerms:
    """The material-independent :class:`ShadingTerms` of an :class:`Incidence` of shape
    ``(N, L)``."""
    e = jnp.transpose(inc.radiance * inc.n_dot_l[..., None], (2, 1, 0))
    w = schlick_weight(inc.h_dot_v).T
    return ShadingTerms(e, w, inc.n_dot_v.T, inc.n_dot_l.T, inc.n_dot_h.T,
                        _sum_lights(e * (1.0 - w)))


def _specular_bases(roughness, terms: ShadingTerms, geometry):
    lobe = cook_torrance_lobe(ndf_ggx(terms.n_dot_h, alpha_from_roughness(roughness)),
                              geometry_smith(terms.n_dot_v, terms.n_dot_l, roughness, geometry),
                              terms.n_dot_v, terms.n_dot_l)
    el = terms.irradiance * lobe
    c = _sum_lights(el * terms.schlick)
    return _sum_lights(el) - c, c


@functools.partial(jax.custom_jvp, nondiff_argnums=(2,))
def specular_bases(roughness, terms: ShadingTerms, geometry="schlick-ggx"):
    """``(B, C)`` of :class:`ShadingTerms` at a scalar ``roughness``, each ``(3, N)``.

    Its derivative is computed once per call, whatever the number of tangents: a fit's
    Jacobian costs two passes over the pixels instead of one per parameter. (``terms`` is data:
    its tangent is taken as zero.)"""
    return _specular_bases(roughness, terms, geometry)


@specular_bases.defjvp
def _specular_bases_jvp(geometry, primals, tangents):
    roughness, terms = primals
    out, d_out = jax.jvp(lambda r: _specular_bases(r, terms, geometry), (roughness,),
                         (jnp.ones_like(roughness),))
    dr = tangents[0]
    return out, tuple(d * dr for d in d_out)


def radiance_from_terms(terms: ShadingTerms, f0, diffuse, roughness, geometry="schlick-ggx"):
    """Outgoing radiance ``(3, N)`` from :class:`ShadingTerms` (linear RGB ``f0``, ``diffuse``
    of shape ``(3,)``): the transpose of :func:`outgoing_radiance` of the same incidence."""
    b, c = specular_bases(roughness, terms, geometry)
    f0, diffuse = f0[:, None], diffuse[:, None]
    return diffuse * (1.0 - f0) / jnp.pi * terms.diffuse_basis + f0 * b + c


def shade(normal, position, lights: LightArrays, f0, diffuse, roughness, geometry="schlick-ggx"):
    """Outgoing linear radiance towards the camera at surface points ``(..., 3)``:
    :func:`outgoing_radiance` of :func:`incidence`. Returns ``(..., 3)``."""
    return outgoing_radiance(incidence(normal, position, lights), f0, diffuse, roughness, geometry)


# what the host calls, from programs kept between runs when the command line asks (pbrfit.programs)
incidence_kept = kept(incidence, "render.incidence")
shading_terms_kept = kept(shading_terms, "render.shading_terms")
_radiance_from_terms = kept(jax.jit(radiance_from_terms, static_argnames="geometry"), "render.radiance_from_terms")


def check_geometry(geometry: str) -> str:
    if geometry not in GEOMETRIES:
        raise InputError(f"unknown geometry {geometry!r}; choose one of {', '.join(GEOMETRIES)}")
    return geometry


def render(material: Material, scene: Scene, *, geometry: str = "schlick-ggx") -> np.ndarray:
    """Render ``material`` on the scene's sphere: linear radiance, ``(height, width, 3)``
    float32, row 0 at the top, 0 off the sphere. ``geometry`` is ``"schlick-ggx"`` (the
    lecture's, default) or ``"smith-ggx"`` (exact Smith G1 of GGX)."""
    check_geometry(geometry)
    geom = pixel_geometry(scene)
    idx = np.flatnonzero(geom.mask)
    # The same incidence as the fit computes (pbrfit.fit), value for value: at roughness 0.05
    # one float32 rounding step of n.h changes the GGX peak by ~2%, so a render and a fit
    # that rounded n.h differently would disagree at the highlight.
    inc = incidence_kept(geom.normal.reshape(-1, 3)[idx], geom.position.reshape(-1, 3)[idx],
                         light_arrays(scene))
    out = np.zeros((geom.mask.size, 3), np.float32)
    out[idx] = np.asarray(_radiance_from_terms(shading_terms_kept(inc), *material.shading_params(),
                                               geometry=geometry)).T
    return out.reshape(*geom.mask.shape, 3)
