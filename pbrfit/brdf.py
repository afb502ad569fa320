"""The lecture's BRDF, one named function per term.

Every formula of the PBR lecture (after learnopengl.com's "PBR Theory") lives here and only
here, written as in the lecture, as pure JAX functions of cosines. They broadcast over any
leading axes, are differentiable, and are jit- and vmap-able.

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

from .choices import ALPHA_MIN, GEOMETRIES

__all__ = [
    "ALPHA_MIN",
    "DIELECTRIC_F0",
    "GEOMETRIES",
    "alpha_from_roughness",
    "f_r",
    "cook_torrance",
    "cook_torrance_lobe",
    "f0_from_metallic",
    "fresnel_schlick",
    "geometry_schlick_ggx",
    "geometry_smith",
    "geometry_smith_ggx_g1",
    "k_direct",
    "k_ibl",
    "lambert",
    "ndf_ggx",
    "schlick_weight",
]

#: F0 of every non-metal in the metallic workflow (the lecture: "we can simply set it to 0.04").
DIELECTRIC_F0 = 0.04


#: Denominator guard of the Cook-Torrance term, where ``4 (n.v)(n.l) -> 0``.
_EPS_DENOM = 1e-7



def alpha_from_roughness(roughness):
    """GGX width ``alpha = max(roughness**2, ALPHA_MIN)`` from perceptual roughness."""
    return jnp.maximum(jnp.square(roughness), ALPHA_MIN)


def f0_from_metallic(albedo, metallic):
    """Metallic workflow F0: ``mix(0.04, albedo, metallic)`` (linear RGB).

    Non-metals reflect 4% at normal incidence; metals reflect their albedo colour.
    """
    metallic = jnp.asarray(metallic)[..., None]
    return DIELECTRIC_F0 * (1.0 - metallic) + jnp.asarray(albedo) * metallic


def schlick_weight(cos_theta):
    """Schlick's interpolation weight ``(1 - cos_theta)^5`` (0 head-on, 1 at grazing)."""
    return (1.0 - jnp.clip(jnp.asarray(cos_theta), 0.0, 1.0)) ** 5


def fresnel_schlick(cos_theta, f0):
    """Schlick's Fresnel: ``F = F0 + (1 - F0) (1 - cos_theta)^5``.

    ``cos_theta`` is ``h.v`` (view direction against the half vector); ``f0`` is the linear RGB
    reflectance at normal incidence. Returns linear RGB, broadcast over ``cos_theta[..., None]``.
    """
    return f0 + (1.0 - f0) * schlick_weight(cos_theta)[..., None]


def ndf_ggx(n_dot_h, alpha):
    """GGX / Trowbridge-Reitz normal distribution.

    ``D = alpha^2 / (pi ((n.h)^2 (alpha^2 - 1) + 1)^2)`` with ``alpha = roughness^2``.
    """
    a2 = jnp.square(alpha)
    denom = jnp.square(n_dot_h) * (a2 - 1.0) + 1.0
    return a2 / (jnp.pi * jnp.square(denom))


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
    if geometry == "schlick-ggx":
        k = k_direct(roughness)
        return geometry_schlick_ggx(n_dot_v, k) * geometry_schlick_ggx(n_dot_l, k)
    if geometry == "smith-ggx":
        alpha = alpha_from_roughness(roughness)
        return geometry_smith_ggx_g1(n_dot_v, alpha) * geometry_smith_ggx_g1(n_dot_l, alpha)
    raise ValueError(f"unknown geometry {geometry!r}; choose one of {', '.join(GEOMETRIES)}")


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


def f_r(n_dot_v, n_dot_l, n_dot_h, h_dot_v, f0, diffuse, roughness, geometry="schlick-ggx"):
    """The lecture's full BRDF ``f_r = kD f_lambert + f_cook-torrance``, in linear RGB.

    ``kS = F`` (Schlick, at ``h.v``) and ``kD = 1 - kS``. ``diffuse`` is the effective diffuse
    colour: ``albedo (1 - metallic)`` in the metallic workflow, which makes the lecture's
    ``kD = (1 - kS)(1 - metallic)``; the free diffuse albedo in the specular workflow. The
    specular term already contains ``F``, so ``kS`` is not applied twice.
    """
    alpha = alpha_from_roughness(roughness)
    f = fresnel_schlick(h_dot_v, f0)
    d = ndf_ggx(n_dot_h, alpha)
    g = geometry_smith(n_dot_v, n_dot_l, roughness, geometry)
    k_d = 1.0 - f
    return k_d * lambert(diffuse) + cook_torrance(d, f, g, n_dot_v, n_dot_l)
