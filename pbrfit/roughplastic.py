"""How Mitsuba 3's ``roughplastic`` renders a diffuse colour, against pbrfit's Lambert term
(NumPy only): measured figures, for the export's warning.

``roughplastic``'s diffuse is ``diffuse_reflectance / (1 - internal reflectance)`` (its default
``nonlinear`` false) times ``1/eta^2`` and the rough interface's transmittance towards the light
and the viewer, both tabulated by Mitsuba from its microfacet model at the BSDF's alpha; pbrfit's
is ``(1 - F(h.v)) diffuse / pi`` with Schlick's F. Their ratio depends on the roughness, the
index and the angles (head-on 1.03 at roughness 0.1 and 0.41 at 1 for index 1.5; 0.22 at 1 with
light and view at 60 degrees), so no one factor of ``diffuse_reflectance`` makes them agree: the
export writes the fitted colour and says how far Mitsuba's rendering of it is.
"""

from __future__ import annotations

import numpy as np

__all__ = ["AT_60", "HEAD_ON", "IORS", "ROUGHNESSES", "diffuse_ratio"]

#: The rows' ``int_ior`` and the columns' roughness (alpha = roughness^2, floored at 1e-3).
IORS = (1.3, 1.5, 2.0)
ROUGHNESSES = np.linspace(0.0, 1.0, 11)
#: roughplastic's diffuse over pbrfit's, for the same colour, measured with Mitsuba 3.9.1's
#: ``eval`` (scalar_rgb, ``specular_reflectance`` 0 to leave the diffuse alone): light and view
#: along the normal, and both 60 degrees from it, 90 degrees apart in azimuth.
HEAD_ON = np.array([
    [1.037, 1.034, 1.020, 0.979, 0.912, 0.831, 0.753, 0.688, 0.634, 0.589, 0.547],
    [1.035, 1.033, 1.016, 0.963, 0.875, 0.769, 0.668, 0.582, 0.513, 0.456, 0.407],
    [0.999, 1.002, 0.978, 0.896, 0.767, 0.624, 0.499, 0.401, 0.327, 0.270, 0.225]])
AT_60 = np.array([
    [0.962, 0.959, 0.943, 0.900, 0.828, 0.738, 0.643, 0.548, 0.454, 0.365, 0.287],
    [0.932, 0.930, 0.913, 0.861, 0.776, 0.673, 0.567, 0.467, 0.374, 0.292, 0.223],
    [0.889, 0.892, 0.870, 0.794, 0.677, 0.547, 0.428, 0.328, 0.246, 0.181, 0.130]])


def diffuse_ratio(roughness: float, ior: float) -> tuple[float, float]:
    """roughplastic's diffuse over pbrfit's, head-on and at 60 degrees, at ``roughness`` and
    ``ior`` (linear in both between the measured ones; the index clamped to 1.3-2.0)."""
    at = lambda table: float(np.interp(np.clip(ior, IORS[0], IORS[-1]), IORS,
                                       [np.interp(roughness, ROUGHNESSES, row) for row in table]))
    return at(HEAD_ON), at(AT_60)
