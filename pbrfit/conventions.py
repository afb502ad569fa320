"""Conversions between the conventions renderers use for the same material.

* roughness (perceptual, glTF / Unreal / Blender / the lecture's code) <-> GGX ``alpha =
  roughness^2`` (Mitsuba's ``alpha``, the lecture slide's "alpha") <-> Schlick-GGX ``k``
  (``k_direct = (roughness + 1)^2 / 8``, ``k_IBL = roughness^2 / 2``);
* sRGB-encoded <-> linear colours (IEC 61966-2-1: written out here, because importing
  colour-science adds 1.2 s to every start-up; the tests hold it to colour-science's);
* F0 <-> index of refraction for dielectrics: ``F0 = ((n - 1) / (n + 1))^2``,
  ``n = (1 + sqrt(F0)) / (1 - sqrt(F0))``.
"""

from __future__ import annotations

import numpy as np

from .errors import InputError
from .ior import f0_from_ior

__all__ = ["alpha_to_roughness", "f0_to_ior", "ior_to_f0", "k_direct", "k_ibl",
           "linear_to_srgb", "roughness_to_alpha", "srgb_to_linear"]


def _unit(name: str, values, note: str = "") -> np.ndarray:
    """``values`` as float64, refused unless every one is in [0, 1]: a perceptual roughness and
    its alpha live there (a negative one squared would pass for a positive one)."""
    v = np.asarray(values, float)
    if not np.all((v >= 0) & (v <= 1)):
        raise InputError(f"{name} must be in [0, 1]{note}, got {np.round(v, 6).tolist()}")
    return v


def roughness_to_alpha(roughness):
    """GGX ``alpha = roughness^2`` (without pbrfit's rendering floor); roughness in [0, 1]."""
    return np.square(_unit("roughness", roughness))


def alpha_to_roughness(alpha):
    """Perceptual roughness ``sqrt(alpha)``; alpha in [0, 1]."""
    return np.sqrt(_unit("alpha", alpha, " (alpha = roughness^2)"))


def k_direct(roughness):
    """The lecture's Schlick-GGX ``k`` for point lights: ``(roughness + 1)^2 / 8`` (in float64;
    :func:`pbrfit.brdf.k_direct` is the renderer's, in JAX: this module is NumPy-only, for the
    command line's start-up; tests/test_brdf.py holds the two together); roughness in [0, 1]."""
    return np.square(_unit("roughness", roughness) + 1.0) / 8.0


def k_ibl(roughness):
    """Schlick-GGX ``k`` for image-based lighting: ``roughness^2 / 2`` (in float64;
    :func:`pbrfit.brdf.k_ibl` is the renderer's, in JAX); roughness in [0, 1]."""
    return np.square(_unit("roughness", roughness)) / 2.0


#: IEC 61966-2-1: linear below the break (0.0031308 linear), a 2.4 power above; decoding breaks
#: at its image, 0.0404499 (the standard rounds it to 0.04045), so that one inverts the other.
_LINEAR_BREAK, _SRGB_SLOPE, _SRGB_OFFSET = 0.0031308, 12.92, 0.055
_SRGB_BREAK = _LINEAR_BREAK * _SRGB_SLOPE


def srgb_to_linear(values):
    """Decode sRGB-encoded values in [0, 1] to linear."""
    v = np.asarray(values, float)
    return np.where(v <= _SRGB_BREAK, v / _SRGB_SLOPE,
                    ((np.maximum(v, _SRGB_BREAK) + _SRGB_OFFSET) / (1 + _SRGB_OFFSET)) ** 2.4)


def linear_to_srgb(values):
    """Encode linear values with the sRGB transfer function."""
    v = np.asarray(values, float)
    return np.where(v <= _LINEAR_BREAK, v * _SRGB_SLOPE,
                    (1 + _SRGB_OFFSET) * np.maximum(v, _LINEAR_BREAK) ** (1 / 2.4) - _SRGB_OFFSET)


def ior_to_f0(n):
    """Dielectric F0 ``((n - 1) / (n + 1))^2``."""
    return f0_from_ior(n)


def f0_to_ior(f0):
    """Dielectric index of refraction with reflectance ``f0`` at normal incidence (``f0 < 1``)."""
    f0 = np.asarray(f0, float)
    if np.any(f0 < 0) or np.any(f0 >= 1):
        raise InputError(f"a dielectric's F0 must be in [0, 1), got {f0}; metals have no real IOR")
    s = np.sqrt(f0)
    return (1.0 + s) / (1.0 - s)
