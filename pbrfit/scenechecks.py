"""The rules of a scene's values, checked by its classes' constructors (:mod:`pbrfit.scene`)
on concrete values only: a Python number, a NumPy value, a tuple or list of them
(:func:`pbrfit.material.is_concrete`). A traced value, any ``jax.Array`` and a pytree JAX
rebuilds (:mod:`pbrfit.tracing`) pass unchecked, so ``jit``, ``grad`` and ``vmap`` work as
before and a check costs a few comparisons per constructor.

Each rule is written here once: a scene file's reader (:func:`pbrfit.scene.parse_scene`) checks
the JSON types and lets the constructors check the ranges, re-naming the field of a
:class:`~pbrfit.errors.FieldError` where the file holds it (``lights[0].intensity``).
"""

from __future__ import annotations

import math
import os
import sys
import warnings

import numpy as np

from .errors import FieldError, InputWarning
from .material import is_concrete

__all__ = ["EXPOSURE_MAX", "MAX_FALLOFF", "check_camera", "check_light", "check_scene", "check_sphere",
           "lights_behind", "show_numbers"]

#: The steepest LED fall-off a scene may give (``cos^falloff``; an LED of a 10-degree beam is about 90).
MAX_FALLOFF = 1000.0
#: The widest camera exposure, in stops either way.
EXPOSURE_MAX = 64.0


def show_numbers(value) -> str:
    """A vector as a scene file writes it: ``[1, -1, 1]``."""
    return "[" + ", ".join(f"{float(x):g}" for x in np.ravel(np.asarray(value, float))) + "]"


def _finite(owner: str, field: str, value) -> np.ndarray:
    arr = np.asarray(value, float)
    if not np.all(np.isfinite(arr)):
        raise FieldError(owner, field, f"must be finite, got {show_numbers(arr) if arr.ndim else f'{arr:g}'}")
    return arr


def _at_least(owner: str, field: str, value, low: float, strict: bool = False) -> None:
    arr = _finite(owner, field, value)
    if arr.size and (arr.min() <= low if strict else arr.min() < low):
        raise FieldError(owner, field, f"must be {'>' if strict else '>='} {low:g}, got {arr.min():g}")


def check_light(light) -> None:
    """A :class:`~pbrfit.scene.Light`'s values (its type and fields given: its constructor)."""
    owner = f"a {light.type} light's "
    if is_concrete(light.color):
        if _finite(owner, "color", light.color).min() < 0:
            raise FieldError(owner, "color", f"must have no negative component, got {show_numbers(light.color)}")
    for field in ("position", "direction", "axis"):
        if is_concrete(getattr(light, field)):
            _finite(owner, field, getattr(light, field))
    for field in ("intensity", "irradiance", "falloff"):
        if is_concrete(getattr(light, field)):
            _at_least(owner, field, getattr(light, field), 0.0)
    if is_concrete(light.falloff) and np.max(light.falloff) > MAX_FALLOFF:
        raise FieldError(owner, "falloff", f"must be at most {MAX_FALLOFF:g} (cos^falloff), got "
                                           f"{np.max(light.falloff):g}")


def check_sphere(sphere) -> None:
    """A :class:`~pbrfit.scene.Sphere`'s centre finite and radius above 0."""
    if is_concrete(sphere.center):
        _finite("the sphere's ", "center", sphere.center)
    if is_concrete(sphere.radius):
        _at_least("the sphere's ", "radius", sphere.radius, 0.0, strict=True)


def check_camera(camera) -> None:
    """A :class:`~pbrfit.scene.Camera`'s extent above 0, exposure within
    :data:`EXPOSURE_MAX` stops and a pinhole's field of view within (0, 180) degrees."""
    owner = "a camera's "
    if is_concrete(camera.extent):
        _at_least(owner, "extent", camera.extent, 0.0, strict=True)
    if is_concrete(camera.exposure) and np.max(np.abs(_finite(owner, "exposure", camera.exposure))) > EXPOSURE_MAX:
        raise FieldError(owner, "exposure", f"must be within [-{EXPOSURE_MAX:g}, {EXPOSURE_MAX:g}] stops, got "
                                            f"{float(np.max(np.abs(camera.exposure))):g}")
    if is_concrete(camera.fov) and not np.all((np.asarray(camera.fov) > 0) & (np.asarray(camera.fov) < 180)):
        raise FieldError(owner, "fov", f"must be within (0, 180) degrees (along the shorter image axis), got "
                                       f"{float(np.asarray(camera.fov).ravel()[0]):g}")


def _vector(value):
    """``value`` as a float64 3-vector if it is one, concrete; else None."""
    if not is_concrete(value) or np.shape(value) != (3,):
        return None
    return np.asarray(value, float)


def check_scene(scene) -> None:
    """Refuse a point light inside the sphere (it lights the inside, which no camera sees), and
    warn of the lights that reach no visible point of it (:func:`lights_behind`) beside others
    that do (with none lit, a fit refuses the scene for it)."""
    center, radius = _vector(scene.sphere.center), scene.sphere.radius
    if center is None or not is_concrete(radius) or np.ndim(radius):
        return
    for i, light in enumerate(scene.lights):
        position = _vector(light.position) if light.type == "point" else None
        if position is not None and math.dist(position, center) <= radius:
            raise FieldError("", f"lights[{i}].position", f"{[float(x) for x in position]} is inside the sphere "
                             f"(distance {math.dist(position, center):g} <= radius {float(radius):g}); move the "
                             "light outside it")
    behind = lights_behind(scene)
    if len(behind) == len(scene.lights):
        return          # nothing lit: a fit refuses it (samples.NOTHING_LIT), a render is black
    for i in behind:
        light = scene.lights[i]
        where = (f"at {show_numbers(light.position)}" if light.type == "point"
                 else f"towards {show_numbers(light.direction)}")
        warnings.warn(f"lights[{i}], the {light.type} light {where}, reaches no point of the sphere the camera sees "
                      "(it is behind the sphere; x right, y up, z towards the camera): most likely a sign error; "
                      "check the sign of its z, or leave it out", InputWarning, stacklevel=_outside_pbrfit())


def _outside_pbrfit() -> int:
    """The ``stacklevel`` of the first caller outside pbrfit (and the dataclasses' generated
    ``__init__``): the user's line that built the scene, or read it."""
    package = os.path.dirname(os.path.abspath(__file__))
    frame, level = sys._getframe(1), 1
    while frame is not None and (frame.f_code.co_filename == "<string>"
                                 or os.path.abspath(frame.f_code.co_filename).startswith(package + os.sep)):
        frame, level = frame.f_back, level + 1
    return level


def lights_behind(scene) -> list[int]:
    """The indices of the scene's lights (concrete ones) that light no point of the sphere its
    camera sees: the cap a light reaches (a directional light: the hemisphere facing it; a point
    light at distance ``d``: the cap of half-angle ``acos(r / d)``) and the cap the camera sees
    (orthographic: the hemisphere facing +z; a pinhole at distance ``D``: ``acos(r / D)``) do
    not overlap."""
    center, radius = _vector(scene.sphere.center), scene.sphere.radius
    camera = scene.camera
    if center is None or not is_concrete(radius) or np.ndim(radius):
        return []
    if camera.projection == "perspective":
        eye = _vector(camera.position)
        if eye is None or np.linalg.norm(eye - center) <= radius:
            return []
        seen, seen_half = eye - center, math.acos(radius / np.linalg.norm(eye - center))
    else:
        seen, seen_half = np.array([0.0, 0.0, 1.0]), math.pi / 2
    behind = []
    for i, light in enumerate(scene.lights):
        if light.type == "point":
            towards = _vector(light.position)
            if towards is None or np.linalg.norm(towards - center) <= radius:
                continue
            towards = towards - center
            half = math.acos(radius / np.linalg.norm(towards))
        else:
            towards, half = _vector(light.direction), math.pi / 2
            if towards is None or not towards.any():
                continue
        cos = float(np.dot(towards, seen) / (np.linalg.norm(towards) * np.linalg.norm(seen)))
        if math.acos(min(1.0, max(-1.0, cos))) >= half + seen_half - 1e-6:
            behind.append(i)
    return behind
