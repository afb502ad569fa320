"""The lecture's BRDF, one named function per term.

Every formula of the PBR lecture (after learnopengl.com's "PBR Theory") lives here and only
here, written as in the lecture, as pure JAX functions of cosines. They broadcast over any
leading axes, are differentiable, and are jit- and vmap-able. The light loop's sum rearranged
to be linear in F0 and the diffuse colour (what the renderer and the fit evaluate) is
:mod:`pbrfit.shading`'s: :class:`~pbrfit.shading.ShadingTerms` and its one sum,
:func:`~pbrfit.shading.schlick_radiance`, built from these terms and tested against the loop.

Conventions
-----------
* All colours are **linear** RGB (never sRGB) in the last axis of size 3.
* ``roughness`` is the perceptual roughness of glTF, Unreal, Blender and learnopengl's code;
  the GGX width is ``alpha = roughness**2``. The lecture's slide calls the NDF's parameter
  "alpha" and says "alpha is our roughness": its alpha is our ``alpha``, computed from
  ``roughness`` by :func:`alpha_from_roughness`.
* Cosines (``n_dot_v``, ``n_dot_l``, ``n_dot_h``, ``h_dot_v``) are those of unit vectors that
  point *away* from the surface: ``v`` towards the camera, ``l`` towards the light, and
  ``h = normalize(v + l)``. Callers pass them clamped to ``[0, 1]``.
"""

from __future__ import annotations

import jax.numpy as jnp
import numpy as np

from .choices import ALPHA_MIN, F82_COS, FRESNELS, GEOMETRIES, check

__all__ = [
    "ALPHA_MIN",
    "DIELECTRIC_F0",
    "GEOMETRIES",
    "alpha_from_roughness",
    "f_r",
    "cook_torrance",
    "cook_torrance_lobe",
    "f0_from_metallic",
    "F82_COS",
    "FRESNELS",
    "K2_FLOOR",
    "conductor_from_edge_tint",
    "conductor_from_f0_f82",
    "diffuse_from_metallic",
    "edge_tint_from_conductor",
    "f0_from_conductor",
    "f82_coefficient",
    "fresnel",
    "fresnel_conductor",
    "fresnel_f82",
    "fresnel_schlick",
    "geometry_schlick_ggx",
    "geometry_smith",
    "geometry_smith_ggx_g1",
    "k_direct",
    "k_ibl",
    "lambert",
    "ndf_ggx",
    "schlick_82",
    "schlick_weight",
]

#: F0 of every non-metal in the metallic workflow (the lecture: "we can simply set it to 0.04").
DIELECTRIC_F0 = 0.04


#: Denominator guard of the Cook-Torrance term, where ``4 (n.v)(n.l) -> 0``.
_EPS_DENOM = 1e-7
#: Added to ``k^2`` under :func:`conductor_from_edge_tint`'s root, so that its derivative is finite
#: where ``k = 0``; it moves a reflectance by about this much (float32 keeps 1e-7 of it).
K2_FLOOR = 1e-12



def alpha_from_roughness(roughness):
    """GGX width ``alpha = max(roughness**2, ALPHA_MIN)`` from perceptual roughness."""
    return jnp.maximum(jnp.square(roughness), ALPHA_MIN)


def f0_from_metallic(albedo, metallic):
    """Metallic workflow F0: ``mix(0.04, albedo, metallic)`` (linear RGB).

    Non-metals reflect 4% at normal incidence; metals reflect their albedo colour. NumPy
    arrays in, a NumPy array out (a material's report, no device dispatch); else JAX's.
    """
    xp = np if isinstance(albedo, np.ndarray) and isinstance(metallic, np.ndarray) else jnp
    metallic = xp.asarray(metallic)[..., None]
    return DIELECTRIC_F0 * (1.0 - metallic) + xp.asarray(albedo) * metallic


def diffuse_from_metallic(albedo, metallic):
    """Metallic workflow effective diffuse colour ``albedo (1 - metallic)`` (linear RGB): with
    ``kD = 1 - F`` in :func:`f_r`, the lecture's ``kD = (1 - kS)(1 - metallic)``. Plain
    arithmetic on an RGB array ``albedo`` and a scalar ``metallic``: NumPy in, NumPy out (no JAX
    program on the host), JAX in, JAX out (a Python number's ``1 - metallic`` in float64)."""
    return albedo * (1.0 - metallic)


def schlick_weight(cos_theta):
    """Schlick's interpolation weight ``(1 - cos_theta)^5`` (0 head-on, 1 at grazing)."""
    return (1.0 - jnp.clip(jnp.asarray(cos_theta), 0.0, 1.0)) ** 5


def fresnel_schlick(cos_theta, f0):
    """Schlick's Fresnel: ``F = F0 + (1 - F0) (1 - cos_theta)^5``.

    ``cos_theta`` is ``h.v`` (view direction against the half vector); ``f0`` is the linear RGB
    reflectance at normal incidence. Returns linear RGB, broadcast over ``cos_theta[..., None]``.
    """
    return f0 + (1.0 - f0) * schlick_weight(cos_theta)[..., None]


def fresnel_f82(cos_theta, f0, f82_tint):
    """Hoffman's F82-tint Fresnel (N. Hoffman, "Fresnel Equations Considered Harmful", 2019, in
    the tint form of Adobe's Standard Material and OpenPBR's ``specular_color`` on metals):

        F = Schlick(F0) - a cos(theta) (1 - cos(theta))^6,
        a = Schlick(F0, 1/7) (1 - f82_tint) / ((1/7) (1 - 1/7)^6)

    so that ``F(1/7) = f82_tint * Schlick(F0, 1/7)``: ``f82_tint`` is the reflectance at about
    82 degrees relative to Schlick's; 1 gives Schlick back. RGB ``f0`` and ``f82_tint``."""
    mu = jnp.clip(jnp.asarray(cos_theta), 0.0, 1.0)[..., None]
    return f0 + (1.0 - f0) * (1.0 - mu) ** 5 - f82_coefficient(f0, f82_tint) * mu * (1.0 - mu) ** 6


def schlick_82(f0):
    """Schlick's reflectance at ``cos = 1/7`` (:data:`F82_COS`, 82 degrees), ``F0 + (1 - F0)
    (1 - 1/7)^5``. Plain arithmetic, its constant in Python's float64: NumPy in, NumPy out (no
    JAX program on the host), JAX in, JAX out; the same value as :func:`fresnel_schlick` there to
    float rounding (whose weight is rounded in the input's precision)."""
    return f0 + (1.0 - f0) * (1.0 - F82_COS) ** 5


def f82_coefficient(f0, f82_tint):
    """The ``a`` of :func:`fresnel_f82`, ``Schlick(F0, 1/7) (1 - f82_tint) / ((1/7) (1 - 1/7)^6)``
    (RGB; plain arithmetic as :func:`schlick_82`): the curve and the renderer's F82 bases
    (:func:`pbrfit.shading.radiance_from_terms`) both take it from here."""
    return schlick_82(f0) * (1.0 - f82_tint) / (F82_COS * (1.0 - F82_COS) ** 6)


def fresnel_conductor(cos_theta, eta, k):
    """The exact unpolarised Fresnel reflectance of a conductor of complex index ``eta + i k``
    (per RGB channel) seen from air, ``(R_s + R_p) / 2``, in real arithmetic (as pbrt-v3's
    ``FrConductor``); ``k = 0`` gives a dielectric. Equals ``f0_from_conductor`` head-on."""
    c = jnp.clip(jnp.asarray(cos_theta), 0.0, 1.0)[..., None]
    c2, s2 = c * c, 1.0 - c * c
    eta2, k2 = jnp.square(eta), jnp.square(k)
    t0 = eta2 - k2 - s2
    a2b2 = jnp.sqrt(jnp.maximum(t0 * t0 + 4.0 * eta2 * k2, 1e-30))
    a = jnp.sqrt(jnp.maximum(0.5 * (a2b2 + t0), 1e-30))
    t1, t2 = a2b2 + c2, 2.0 * a * c
    rs = (t1 - t2) / (t1 + t2)
    t3, t4 = c2 * a2b2 + s2 * s2, t2 * s2
    rp = rs * (t3 - t4) / (t3 + t4)
    return 0.5 * (rs + rp)


def f0_from_conductor(eta, k):
    """Reflectance at normal incidence of index ``eta + i k``: ``((eta-1)^2 + k^2) / ((eta+1)^2 + k^2)``
    (arrays of NumPy or JAX, the result of the same)."""
    return ((eta - 1.0) ** 2 + k ** 2) / ((eta + 1.0) ** 2 + k ** 2)


def conductor_from_edge_tint(f0, edge_tint):
    """Gulbrandsen's "artist friendly metallic Fresnel" (JCGT 3(4), 2014): the complex index
    ``(eta, k)`` whose head-on reflectance is ``f0`` (< 1) and whose curve towards grazing is
    set by ``edge_tint`` in [0, 1] (0: the largest ``eta`` that ``f0`` allows, 1: the
    smallest). Every conductor (``k >= 0``) has one ``(f0, edge_tint)``, so a fit can solve in
    these two well-scaled unknowns instead of ``eta`` and ``k``.

    ``k^2 = (r (eta + 1)^2 - (eta - 1)^2) / (1 - r)`` is taken as its factors, ``(hi - eta)(eta -
    (1 - sqrt r) / (1 + sqrt r))`` with ``hi - eta = edge_tint (hi - lo)``: no cancellation, and 0
    exactly at ``edge_tint = 0``. There ``k = sqrt(k^2)`` has an infinite derivative while the
    reflectance (a function of ``k^2``) has none: ``k`` is ``sqrt(k^2 + K2_FLOOR)``, whose
    derivative times ``2 k`` is ``k^2``'s (where ``max(k^2, 0)`` under the root made a fit's
    Jacobian NaN in a channel whose edge tint reached 0: gold's blue, every standard error lost)."""
    r = jnp.clip(f0, 0.0, 0.9999)
    sr = jnp.sqrt(r)
    lo, hi = (1.0 - r) / (1.0 + r), (1.0 + sr) / (1.0 - sr)
    eta = edge_tint * lo + (1.0 - edge_tint) * hi
    k2 = edge_tint * (hi - lo) * (eta - (1.0 - sr) / (1.0 + sr))
    # past the box (an unbounded solver's trial step beyond edge tint 0) no conductor: k = 0 there,
    # by where (a maximum would halve the derivative at 0)
    return eta, jnp.sqrt(jnp.where(k2 < 0, 0.0, k2) + K2_FLOOR)


def edge_tint_from_conductor(eta, k):
    """The inverse of :func:`conductor_from_edge_tint`: ``(f0, edge_tint)`` of ``eta + i k``."""
    r = f0_from_conductor(eta, k)
    sr = jnp.sqrt(r)
    lo, hi = (1.0 - r) / (1.0 + r), (1.0 + sr) / (1.0 - sr)
    return r, jnp.clip((hi - eta) / (hi - lo), 0.0, 1.0)


def conductor_from_f0_f82(f0, f82, steps: int = 60):
    """The conductor ``(eta, k)`` whose exact Fresnel curve has reflectance ``f0`` head-on and
    ``f82`` at ``cos = 1/7`` (82 degrees), per channel: the edge tint of
    :func:`conductor_from_edge_tint` found by bisection (the 82-degree reflectance grows with it
    at every F0). A ``f82`` outside what a conductor of that ``f0`` can reach gives the nearest
    end (edge tint 0 or 1); :func:`fresnel_conductor` of the result tells which."""
    import jax

    f0, f82 = jnp.asarray(f0), jnp.asarray(f82)

    def at(g):
        return fresnel_conductor(F82_COS, *conductor_from_edge_tint(f0, g))

    def halve(_, bounds):
        lo, hi = bounds
        mid = 0.5 * (lo + hi)
        below = at(mid) < f82
        return jnp.where(below, mid, lo), jnp.where(below, hi, mid)

    lo, hi = jax.lax.fori_loop(0, steps, halve, (jnp.zeros_like(f0), jnp.ones_like(f0)))
    return conductor_from_edge_tint(f0, 0.5 * (lo + hi))


def fresnel(cos_theta, f0, kind="schlick", params=None):
    """The Fresnel curve ``kind`` of :data:`FRESNELS`: Schlick of ``f0``; F82 of ``f0`` with
    ``params`` the tint (RGB); the conductor of ``params = (eta, k)`` (``f0`` unused)."""
    check("fresnel", kind)
    if kind == "schlick":
        return fresnel_schlick(cos_theta, f0)
    if kind == "f82":
        return fresnel_f82(cos_theta, f0, params)
    return fresnel_conductor(cos_theta, *params)


def ndf_ggx(n_dot_h, alpha, sin2_h=None):
    """GGX / Trowbridge-Reitz normal distribution.

    ``D = alpha^2 / (pi ((n.h)^2 (alpha^2 - 1) + 1)^2)`` with ``alpha = roughness^2``.

    The denominator is summed as ``sin^2 + cos^2 alpha^2`` of the half vector's angle from the
    normal, the same value: the lecture's form subtracts numbers near 1 where a sharp peak is,
    and float32 rounds ``n.h`` and ``alpha^2 - 1`` there by 6e-8, the size of the peak's
    ``alpha^2`` itself (6e-6 at roughness 0.05) -- a few percent of ``D``; this sum holds
    ``alpha^2`` as a factor. ``sin2_h = 1 - (n.h)^2`` as :class:`pbrfit.geometry.Incidence`
    computes it, without cancellation (``n_dot_h`` is then unused); without it, ``(1 - n.h)(1 + n.h)``.
    """
    a2 = jnp.square(alpha)
    if sin2_h is None:
        sin2_h = (1.0 - n_dot_h) * (1.0 + n_dot_h)
    return a2 / (jnp.pi * jnp.square(sin2_h + (1.0 - sin2_h) * a2))


def k_direct(roughness):
    """Schlick-GGX ``k`` for direct (point) lights: ``(roughness + 1)^2 / 8``."""
    return jnp.square(roughness + 1.0) / 8.0


def k_ibl(roughness):
    """Schlick-GGX ``k`` for image-based lighting: ``roughness^2 / 2``."""
    return jnp.square(roughness) / 2.0


def geometry_schlick_ggx(n_dot_x, k):
    """Schlick-GGX shadowing of one direction: ``G1 = n.x / ((n.x)(1 - k) + k)``."""
    return n_dot_x / (n_dot_x * (1.0 - k) + k)


def geometry_smith_ggx_g1(n_dot_x, alpha):
    """Exact separable Smith G1 of GGX: ``2 / (1 + sqrt(1 + alpha^2 tan^2 theta))``.

    Written as ``2 c / (c + sqrt(c^2 + alpha^2 (1 - c^2)))`` with ``c = n.x``, which is the same
    value and stays finite (0) at grazing angles where ``tan theta`` is infinite.
    """
    c2 = jnp.square(n_dot_x)
    return 2.0 * n_dot_x / (n_dot_x + jnp.sqrt(c2 + jnp.square(alpha) * (1.0 - c2)))


def geometry_smith(n_dot_v, n_dot_l, roughness, geometry="schlick-ggx"):
    """Smith's separable shadowing-masking ``G = G1(v) G1(l)``.

    ``geometry="schlick-ggx"`` is the lecture's term with ``k = k_direct(roughness)``;
    ``geometry="smith-ggx"`` is the exact GGX G1 with ``alpha = roughness^2``.
    """
    check("geometry", geometry)
    if geometry == "schlick-ggx":
        k = k_direct(roughness)
        return geometry_schlick_ggx(n_dot_v, k) * geometry_schlick_ggx(n_dot_l, k)
    alpha = alpha_from_roughness(roughness)
    return geometry_smith_ggx_g1(n_dot_v, alpha) * geometry_smith_ggx_g1(n_dot_l, alpha)


def cook_torrance_lobe(d, g, n_dot_v, n_dot_l):
    """The colourless part of Cook-Torrance, ``D G / (4 (n.v)(n.l))``.

    The denominator is floored at a tiny positive value so that ``n.v -> 0`` or ``n.l -> 0``
    gives a finite value (there ``G -> 0`` too).
    """
    return d * g / jnp.maximum(4.0 * n_dot_v * n_dot_l, _EPS_DENOM)


def cook_torrance(d, f, g, n_dot_v, n_dot_l):
    """Cook-Torrance specular BRDF ``D F G / (4 (n.v)(n.l))``.

    ``f`` is RGB (last axis 3); ``d``, ``g`` and the cosines are scalars per sample.
    """
    return f * cook_torrance_lobe(d, g, n_dot_v, n_dot_l)[..., None]


def lambert(albedo):
    """Lambert diffuse BRDF ``c / pi`` (linear RGB)."""
    return jnp.asarray(albedo) / jnp.pi


def f_r(n_dot_v, n_dot_l, n_dot_h, h_dot_v, f0, diffuse, roughness, geometry="schlick-ggx",
        fresnel_kind="schlick", fresnel_params=None, sin2_h=None):
    """The lecture's full BRDF ``f_r = kD f_lambert + f_cook-torrance``, in linear RGB.

    ``kS = F`` (Schlick, at ``h.v``; or another curve of :func:`fresnel`) and ``kD = 1 - kS``.
    ``diffuse`` is the effective diffuse colour: ``albedo (1 - metallic)`` in the metallic
    workflow, which makes the lecture's ``kD = (1 - kS)(1 - metallic)``; the free diffuse albedo
    in the specular workflow. The specular term already contains ``F``, so ``kS`` is not
    applied twice. ``sin2_h``: as :func:`ndf_ggx`.
    """
    alpha = alpha_from_roughness(roughness)
    f = fresnel(h_dot_v, f0, fresnel_kind, fresnel_params)
    d = ndf_ggx(n_dot_h, alpha, sin2_h)
    g = geometry_smith(n_dot_v, n_dot_l, roughness, geometry)
    k_d = 1.0 - f
    return k_d * lambert(diffuse) + cook_torrance(d, f, g, n_dot_v, n_dot_l)
