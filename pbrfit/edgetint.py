"""The conductor whose exact Fresnel curve follows Schlick's: a fit's metal written for formats
whose metal is an exact conductor (NumPy only).

MaterialX's ``standard_surface`` makes its metal from ``base_color`` and ``specular_color`` by
Gulbrandsen's "artist friendly metallic Fresnel" (JCGT 3(4), 2014; MaterialX's
``mx_artistic_ior``: reflectivity ``base_color * base``, edge colour ``specular_color *
specular``, reflectivity clamped to 0.99) and renders that conductor's exact Fresnel; Mitsuba's
``roughconductor`` renders the exact Fresnel of the ``eta`` and ``k`` it is given. pbrfit's
metal follows Schlick's curve of its F0. :func:`schlick_edge_tint` is the edge tint, per
channel, whose conductor (of that F0 head-on) is nearest Schlick's curve: the least squares
over ``cos`` uniform in (0, 1]. No conductor follows it exactly; the gap is largest for a
low F0 (0.033 at F0 0.13, towards 85 degrees; 0.025 for gold's blue, F0 0.29), below 0.009 for
F0 above 0.5 and 0.005 above 0.7 (:data:`SCHLICK_GAP`, for F0 from 0.005: a channel of F0 0 has
index 1, which reflects nothing at any angle). The default edge tint of 1 (the smallest index
F0 allows) is 0.22 too bright at 74 degrees for gold's blue.
"""

from __future__ import annotations

import numpy as np

from .ior import fresnel_reflectance

__all__ = ["MATERIALX_F0_MAX", "SCHLICK_GAP", "artistic_ior", "schlick_edge_tint"]

#: The reflectivity ``mx_artistic_ior`` clamps ``base_color * base`` to.
MATERIALX_F0_MAX = 0.99
#: The largest difference, at any angle and any F0 in [0.005, 1], between the exact Fresnel of
#: ``artistic_ior(f0, schlick_edge_tint(f0))`` and Schlick's curve of that F0 (measured: 0.0332).
SCHLICK_GAP = 0.035

_COS = (np.arange(256) + 0.5) / 256       # the cosines the fit weighs, uniform in (0, 1]


def artistic_ior(f0, edge_tint, f0_max: float = 0.9999):
    """Gulbrandsen's ``(eta, k)`` of reflectivity ``f0`` and ``edge_tint`` as
    ``mx_artistic_ior`` computes it: ``f0`` clamped to ``[0, f0_max]`` (MaterialX's 0.99:
    :data:`MATERIALX_F0_MAX`), ``eta`` from the largest index ``f0`` allows (edge tint 0) to the
    smallest (1), and the ``k`` that gives ``f0`` head-on. NumPy arrays, broadcast."""
    r = np.clip(np.asarray(f0, np.float64), 0.0, f0_max)
    g = np.asarray(edge_tint, np.float64)
    sr = np.sqrt(r)
    lo, hi = (1.0 - r) / (1.0 + r), (1.0 + sr) / (1.0 - sr)
    eta = g * lo + (1.0 - g) * hi
    k2 = ((eta + 1.0) ** 2 * r - (eta - 1.0) ** 2) / (1.0 - r)
    return eta, np.sqrt(np.maximum(k2, 0.0))


def schlick_edge_tint(f0, f0_max: float = 0.9999) -> np.ndarray:
    """Per channel, the edge tint in [0, 1] whose conductor ``artistic_ior(f0, tint, f0_max)``
    has the exact Fresnel curve nearest Schlick's of ``f0`` (least squares over ``cos`` uniform
    in (0, 1]; on a grid of 0.01, then of 1e-4 around its best). Gold's F0 (1, 0.71, 0.29) gives
    (1, 0.967, 0.589) at MaterialX's clamp."""
    f0 = np.atleast_1d(np.asarray(f0, np.float64))
    target = f0[:, None] + (1.0 - f0[:, None]) * (1.0 - _COS) ** 5
    columns = np.arange(f0.size)

    def best(grid):                      # grid: (tints, channels) -> the best tint of each channel
        eta, k = artistic_ior(f0, grid, f0_max)
        curve = fresnel_reflectance(eta[..., None] + 1j * k[..., None], _COS)
        return grid[np.square(curve - target).mean(-1).argmin(0), columns]

    coarse = best(np.repeat(np.linspace(0.0, 1.0, 101)[:, None], f0.size, 1))
    return best(np.clip(coarse + np.linspace(-0.01, 0.01, 201)[:, None], 0.0, 1.0))
