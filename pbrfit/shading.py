"""The point-light rendering equation on the sphere: the lecture's light loop, and the renderer.

    Lo(p, v) = sum over lights of (kD albedo / pi + D F G / (4 (n.v)(n.l))) * radiance * max(n.l, 0)

exactly the lecture's loop (``light += (diffuse + specular) * radiance * NdotL``,
:func:`outgoing_radiance`); the BRDF terms are in :mod:`pbrfit.brdf`, the light paths in
:mod:`pbrfit.geometry`. :class:`ShadingTerms` rearranges the same sum so that it is linear in
F0 and the diffuse colour: the fit (:mod:`pbrfit.fitting`) and :func:`render` both compute
their radiance through it, so a render and a fit agree value for value. Output is linear
radiance, shape ``(height, width, 3)``, row 0 at the top of the image; pixels off the sphere
are 0.
"""

from __future__ import annotations

import functools
from typing import NamedTuple

import jax
import jax.numpy as jnp
import numpy as np

from .aot import kept, padded_rows, padded_size
from .brdf import (
    alpha_from_roughness,
    cook_torrance_lobe,
    diffuse_from_metallic,
    f0_from_metallic,
    f82_coefficient,
    f_r,
    fresnel_conductor,
    geometry_smith,
    ndf_ggx,
    schlick_weight,
)
from .choices import check, check_supersample
from .errors import InputError
from .geometry import (
    Incidence,
    LightArrays,
    incidence,
    incidence_at,
    light_arrays,
    pixel_geometry,
    subpixel_geometry,
    surface_geometry,
    traced_geometry,
    traced_lights,
)
from .material import Material
from .normals import NormalMap
from .scene import Scene
from .tracing import is_traced

__all__ = ["ShadingTerms", "outgoing_radiance", "radiance_at", "radiance_from_terms", "render", "schlick_radiance",
           "shade", "shading_terms", "shading_terms_kept", "shading_terms_samples_last", "specular_bases"]


def outgoing_radiance(inc: Incidence, f0, diffuse, roughness, geometry="schlick-ggx", fresnel_kind="schlick",
                      fresnel_params=None):
    """The lecture's light loop: ``Lo = sum_lights f_r * radiance * max(n.l, 0)``.

    ``f0`` and ``diffuse`` are linear RGB ``(3,)``, ``roughness`` a scalar; ``fresnel_kind``
    and ``fresnel_params`` as :func:`pbrfit.brdf.fresnel`. Returns ``(..., 3)``.
    """
    brdf = f_r(inc.n_dot_v, inc.n_dot_l, inc.n_dot_h, inc.h_dot_v, f0, diffuse, roughness, geometry,
               fresnel_kind, fresnel_params, inc.sin2_h)
    return jnp.sum(brdf * inc.radiance * inc.n_dot_l[..., None], axis=-2)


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
    sin2_h: jax.Array          # 1 - (n.h)^2, without cancellation (Incidence)
    diffuse_basis: jax.Array   # A, (3, N)

    def in_units(self, unit) -> ShadingTerms:
        """The terms of radiance measured in ``unit`` (a fit's: its image's mean): ``E`` and
        ``A`` divided by it, the rest unchanged (radiance is linear in them)."""
        return self._replace(irradiance=self.irradiance / unit, diffuse_basis=self.diffuse_basis / unit)


def _sum_lights(x):
    """``sum(x, axis=1)`` over the lights of ``(3, L, N)``, unrolled: XLA's CPU reduction over
    a short middle axis is ~50x slower than these vectorised additions along ``N``."""
    return functools.reduce(jnp.add, [x[:, i] for i in range(x.shape[1])])


@jax.jit
def shading_terms(inc: Incidence) -> ShadingTerms:
    """The material-independent :class:`ShadingTerms` of an :class:`Incidence` of shape
    ``(N, L)``."""
    return shading_terms_samples_last(inc._replace(n_dot_v=inc.n_dot_v.T, n_dot_l=inc.n_dot_l.T, n_dot_h=None,
                                                   h_dot_v=inc.h_dot_v.T, sin2_h=inc.sin2_h.T))


def shading_terms_samples_last(inc: Incidence) -> ShadingTerms:
    """:func:`shading_terms` of an :class:`Incidence` whose cosines are laid out as the terms'
    are, the sample axis last (``(L, N)``; its radiance ``(N, L, 3)`` as in any incidence).
    What a fit's host hands its program (:func:`pbrfit.fitting.schedule.padded_incidence`
    pads and lays out in one copy): a program compiles each transpose as a kernel of its own
    (53 k samples, 3 lights: compiled in 0.17-0.27 s and run in 4.3-4.7 ms with every input
    ``(N, L)``; 0.09 s and 1.4-2.2 ms so). The radiance stays: transposed on the host, its copy
    took 16 ms against 3.6 ms at 823 k samples, in the program it costs one fusion."""
    e = jnp.transpose(inc.radiance, (2, 1, 0)) * inc.n_dot_l[None]
    w = schlick_weight(inc.h_dot_v)
    return ShadingTerms(e, w, inc.n_dot_v, inc.n_dot_l, inc.sin2_h, _sum_lights(e * (1.0 - w)))


def _lobe(roughness, terms: ShadingTerms, geometry):
    """``D G / (4 (n.v)(n.l))`` per light and sample ``(L, N)``."""
    return cook_torrance_lobe(ndf_ggx(None, alpha_from_roughness(roughness), terms.sin2_h),
                              geometry_smith(terms.n_dot_v, terms.n_dot_l, roughness, geometry),
                              terms.n_dot_v, terms.n_dot_l)


def _specular_bases(roughness, terms: ShadingTerms, geometry):
    lobe = _lobe(roughness, terms, geometry)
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


def schlick_radiance(f0, diffuse, a, b, c):
    """The sum of :class:`ShadingTerms`, ``Lo = diffuse (1 - F0) / pi * A + F0 * B + C`` per
    channel, of colours ``(3,)`` and bases ``(3, N)``: the one place it is written, for
    :func:`radiance_from_terms`, the profile start (:func:`pbrfit.fitting.start.profile_start`)
    and the structured normal equations (:mod:`pbrfit.fitting.objective`), whose bases may be
    pixel means of the terms' (traced into each program, it compiles as the sum written there)."""
    return (diffuse * (1.0 - f0) / jnp.pi)[:, None] * a + f0[:, None] * b + c


def radiance_from_terms(terms: ShadingTerms, f0, diffuse, roughness, fresnel_params=None, geometry="schlick-ggx",
                        fresnel_kind="schlick"):
    """Outgoing radiance ``(3, N)`` from :class:`ShadingTerms` (linear RGB ``f0``, ``diffuse``
    of shape ``(3,)``): the transpose of :func:`outgoing_radiance` of the same incidence.
    ``fresnel_kind`` and ``fresnel_params`` as :func:`pbrfit.brdf.fresnel` (the params are data,
    positional, so that a kept program takes them as arguments).

    Schlick's curve is linear in F0 (the bases ``A``, ``B``, ``C``). Hoffman's F82 term
    ``- a (h.v)(1 - h.v)^6`` adds two bases, ``P = sum E q`` and ``Q(roughness) = sum E lobe q``
    with ``q = (h.v)(1 - h.v)^6``, and stays linear in F0 at a fixed tint. The exact conductor
    is not linear in anything: it is summed over the lights at each evaluation (the cost of a
    render, not of the bases)."""
    if fresnel_kind == "conductor":
        return _conductor_radiance(terms, diffuse, roughness, geometry, *fresnel_params)
    b, c = specular_bases(roughness, terms, geometry)
    out = schlick_radiance(f0, diffuse, terms.diffuse_basis, b, c)
    if fresnel_kind == "f82":
        f0, diffuse = f0[:, None], diffuse[:, None]
        mu = _cos_hv(terms)
        q = mu * (1.0 - mu) ** 6                                            # (L, N)
        p_basis = _sum_lights(terms.irradiance * q)
        q_basis = _sum_lights(terms.irradiance * _lobe(roughness, terms, geometry) * q)
        out = out + f82_coefficient(f0, fresnel_params[:, None]) * (diffuse / jnp.pi * p_basis - q_basis)
    return out


def _cos_hv(terms: ShadingTerms):
    """``h.v`` per light and sample, from Schlick's weight ``w = (1 - h.v)^5`` the terms keep."""
    return 1.0 - jnp.power(terms.schlick, 0.2)


def _conductor_radiance(terms: ShadingTerms, diffuse, roughness, geometry, eta, k):
    f = jnp.moveaxis(fresnel_conductor(_cos_hv(terms), eta, k), -1, 0)          # (3, L, N)
    lobe = _lobe(roughness, terms, geometry)
    return _sum_lights(terms.irradiance * (lobe * f + diffuse[:, None, None] * (1.0 - f) / jnp.pi))


def shade(normal, position, lights: LightArrays, f0, diffuse, roughness, geometry="schlick-ggx"):
    """Outgoing linear radiance towards the camera at surface points ``(..., 3)``:
    :func:`outgoing_radiance` of :func:`incidence`. Returns ``(..., 3)``."""
    return outgoing_radiance(incidence(normal, position, lights), f0, diffuse, roughness, geometry)


# what the host calls, from programs kept between runs when the command line asks (pbrfit.aot)
shading_terms_kept = kept(shading_terms, "shading.shading_terms")
_radiance_from_terms = kept(jax.jit(radiance_from_terms, static_argnames=("geometry", "fresnel_kind")),
                            "shading.radiance_from_terms")


def radiance_at(inc: Incidence, material: Material, geometry: str = "schlick-ggx") -> np.ndarray:
    """The render of ``material`` at the samples of an :class:`~pbrfit.geometry.Incidence` of
    shape ``(N, L)``: linear radiance ``(N, 3)`` float32, through the same programs as
    :func:`render` (so a prediction at held-out samples is the renderer's, value for value)."""
    check("geometry", geometry)
    n = len(inc.n_dot_l)
    size = padded_size(n)           # the programs of a padded count: another N reuses them
    inc = Incidence(*(padded_rows(x, size) for x in inc))
    return np.asarray(_radiance_from_terms(shading_terms_kept(inc), *material.shading_params(),
                                           material.fresnel_params(), geometry=geometry,
                                           fresnel_kind=material.fresnel)).T[:n]


def render(material: Material, scene: Scene, *, geometry: str = "schlick-ggx", supersample: int = 1,
           normals=None, depth=None) -> np.ndarray:
    """Render ``material`` on the scene's sphere (or on the surface of a normal map
    ``normals``, at world z ``depth``: :mod:`pbrfit.normals`): linear radiance,
    ``(height, width, 3)``, row 0 at the top, 0 off the surface. ``geometry`` is
    ``"schlick-ggx"`` (the lecture's, default) or ``"smith-ggx"`` (exact Smith G1 of GGX).
    ``supersample=S`` renders each pixel as the mean of ``S x S`` rays over its square (a
    camera's area average: the silhouette's pixels partly covered, highlights of a few pixels
    integrated), as ``fit(..., supersample=S)`` models it.

    Called on concrete values it returns a NumPy float32 array (the sphere's geometry computed
    in float64, as the fit sees it). Inside ``jax.jit``, ``jax.grad``, ``jax.vmap`` (any field
    of ``material`` or ``scene`` traced: they are pytrees, :mod:`pbrfit.tracing`) it is pure
    JAX and returns a ``jax.Array`` in the inputs' precision, differentiable in every number
    of the material, the lights, the camera's exposure and extent and the sphere; the image
    size, the workflow and the light types are static (a new value never recompiles)."""
    check("geometry", geometry)
    if not isinstance(material, Material):
        raise InputError("render() takes a Material (Material.metallic_workflow, .specular_workflow or "
                         f".from_table), got {type(material).__name__}")
    if not isinstance(scene, Scene):
        raise InputError("render() needs a Scene (default_scene(), load_scene(path) or Scene.from_dict(data)), "
                         f"got {type(scene).__name__}")
    supersample = check_supersample(supersample)
    if normals is not None:
        if supersample > 1 or is_traced(material, scene):
            raise InputError("render() of a normal map takes concrete values at pixel centres; pass "
                             "supersample=1 outside jax.jit")
        normals = normals if isinstance(normals, NormalMap) else NormalMap.from_array(normals)
        return _render_at(material, surface_geometry(scene, normals, depth), light_arrays(scene), geometry)
    if is_traced(material, scene):
        if supersample > 1:
            raise InputError("render() supersamples concrete values only; inside jax.jit or jax.grad pass "
                             "supersample=1 (or render a larger image and average its pixels)")
        return _render_traced(material, scene, geometry)
    if supersample > 1:
        return _render_supersampled(material, scene, geometry, supersample)
    return _render_at(material, pixel_geometry(scene), light_arrays(scene), geometry)


def _render_at(material: Material, geom, lights, geometry: str) -> np.ndarray:
    """:func:`render` at the pixels of a :class:`~pbrfit.geometry.PixelGeometry`."""
    idx = np.flatnonzero(geom.mask)
    # The same incidence as the fit computes (pbrfit.fitting), value for value: a render and a fit
    # that rounded their cosines differently would disagree by a few float32 roundings.
    inc = incidence_at(geom, idx, lights)
    out = np.zeros((geom.mask.size, 3), np.float32)
    out[idx] = radiance_at(inc, material, geometry)
    _check_finite(out[idx])
    return out.reshape(*geom.mask.shape, 3)


def _check_finite(radiance) -> None:
    bad = int((~np.isfinite(radiance)).any(-1).sum())
    if bad:
        raise InputError(f"the render is not finite on {bad} sphere pixels (float32 overflow): the scene's "
                         "light powers or distances are too extreme; use units closer to the sphere's size")


def _render_supersampled(material: Material, scene: Scene, geometry: str, supersample: int) -> np.ndarray:
    """:func:`render` of the mean of each pixel's rays (:func:`~pbrfit.geometry.subpixel_geometry`),
    every pixel a ray of which meets the sphere; a ray that misses it adds 0."""
    sub = subpixel_geometry(scene, supersample)
    rays = supersample * supersample
    hit = sub.mask.reshape(-1, rays)
    idx = np.flatnonzero(hit.any(-1))
    inc = incidence_at(sub, idx, light_arrays(scene))
    out = np.zeros((hit.shape[0], 3), np.float32)
    out[idx] = radiance_at(inc, material, geometry).reshape(len(idx), rays, 3).mean(1)
    _check_finite(out[idx])
    return out.reshape(*sub.mask.shape[:2], 3)


def _render_traced(material: Material, scene: Scene, geometry: str):
    """:func:`render` in JAX. With only the material traced, the concrete render's own steps
    (geometry in float64, then the shading terms), so the two agree to float32 rounding; with
    the scene traced, the light loop over every pixel of the image (the geometry in the traced
    precision), those off the sphere set to 0."""
    albedo = jnp.asarray(material.albedo)
    if material.fresnel == "conductor":
        f0, diffuse = None, albedo
        params = (jnp.asarray(material.eta), jnp.asarray(material.k))
    elif material.model == "specular":
        f0, diffuse = jnp.asarray(material.specular_f0), albedo
        params = None if material.f82_tint is None else jnp.asarray(material.f82_tint)
    else:
        f0, diffuse = f0_from_metallic(albedo, material.metallic), diffuse_from_metallic(albedo, material.metallic)
        params = None
    if not is_traced(scene):
        geom = pixel_geometry(scene)
        idx = np.flatnonzero(geom.mask)
        with jax.ensure_compile_time_eval():    # the concrete render's incidence, value for value
            inc = incidence_at(geom, idx, light_arrays(scene))
        radiance = radiance_from_terms(shading_terms(inc), f0, diffuse, material.roughness, params,
                                       geometry=geometry, fresnel_kind=material.fresnel).T
        return jnp.zeros((geom.mask.size, 3), radiance.dtype).at[idx].set(radiance).reshape(*geom.mask.shape, 3)
    geom = traced_geometry(scene)
    inc = incidence(geom.normal, geom.position, traced_lights(scene), geom.view)
    radiance = outgoing_radiance(inc, f0, diffuse, material.roughness, geometry, material.fresnel, params)
    return jnp.where(geom.mask[..., None], radiance, 0.0)
