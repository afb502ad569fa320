"""The names of pbrfit's choices and its limits, and the one check of a chosen name.

NumPy-free and JAX-free: the command line builds its help from these, so that
``pbrfit --help`` answers at once. Every ``model=``, ``geometry=``, ``fresnel=``, ``scale=``,
``loss=``, ``encoding=`` and ``dtype=`` of the API and the CLI, and every other name chosen from a
list (an export format, a Mitsuba BSDF, a table's format and colour space, a photograph layout)
goes through :func:`check`, so that the message for an unknown name is the same everywhere.
"""

from __future__ import annotations

from .errors import InputError

__all__ = ["ALPHA_MIN", "DTYPES", "ENCODINGS", "ENCODING_NAMES", "F82_COS", "FRESNELS", "GEOMETRIES", "LOSSES",
           "MAX_SUPERSAMPLE", "MITSUBA_BSDFS", "MODELS", "SCALES", "TABLE_FORMATS", "check", "check_supersample"]

#: Parametrisations of a material: albedo/metallic/roughness or F0/diffuse/roughness.
MODELS = ("metallic", "specular")
#: The Fresnel curves: the lecture's Schlick, Hoffman's F82 tint, the exact conductor (n, k).
FRESNELS = ("schlick", "f82", "conductor")
#: The selectable shadowing-masking terms.
GEOMETRIES = ("schlick-ggx", "smith-ggx")
#: Camera unknowns a fit can solve for: none, one exposure, or one scale per channel.
SCALES = ("none", "exposure", "white-balance")
#: Losses: plain least squares, or robust ones solved by iteratively reweighted least squares.
LOSSES = ("linear", "huber", "cauchy")
#: How integer image files encode their values.
ENCODINGS = ("srgb", "linear")
#: Each encoding as messages name it.
ENCODING_NAMES = {"srgb": "sRGB", "linear": "linear"}
#: The float widths of a fit.
DTYPES = ("float32", "float64")
#: The Mitsuba 3 BSDFs an export chooses between (pbrfit.exports.mitsuba_dict).
MITSUBA_BSDFS = ("principled", "rough")
#: The formats of a table of F0 or fits (pbrfit.table.format_rows).
TABLE_FORMATS = ("md", "csv", "json")
#: Smallest GGX alpha (as in Mitsuba 3): keeps the NDF finite as roughness -> 0.
ALPHA_MIN = 1e-3

#: ``cos(82 degrees)`` as Hoffman's F82 model takes it: ``1/7`` (81.8 degrees).
F82_COS = 1.0 / 7.0

#: The most rays per pixel side a supersampled render or fit takes (16 x 16 = 256 per pixel).
MAX_SUPERSAMPLE = 16

_CHOICES = {"model": MODELS, "geometry": GEOMETRIES, "scale": SCALES, "loss": LOSSES, "fresnel": FRESNELS,
            "encoding": ENCODINGS, "dtype": DTYPES, "Mitsuba BSDF": MITSUBA_BSDFS, "table format": TABLE_FORMATS}


def check(kind: str, value, names=None):
    """``value`` if it is one of the choices of ``kind`` (``"model"``, ``"geometry"``,
    ``"fresnel"``, ``"scale"``, ``"loss"``, ``"encoding"``, ``"dtype"``, ``"Mitsuba BSDF"``,
    ``"table format"``; or ``names``, for a kind whose names live with their module: an
    export format, a colour space, a photograph layout), else an
    :class:`~pbrfit.errors.InputError` that lists them."""
    names = _CHOICES[kind] if names is None else names
    if value not in names:
        raise InputError(f"unknown {kind} {value!r}; choose one of {', '.join(names)}")
    return value


def check_supersample(value) -> int:
    """``value`` if it is a whole number of rays per pixel side from 1 to
    :data:`MAX_SUPERSAMPLE`, else an :class:`~pbrfit.errors.InputError` that says so."""
    if isinstance(value, bool) or not hasattr(value, "__index__") or not 1 <= value <= MAX_SUPERSAMPLE:
        raise InputError(f"supersample must be a whole number from 1 to {MAX_SUPERSAMPLE} (rays per pixel side), "
                         f"got {value!r}")
    return int(value)
