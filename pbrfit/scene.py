"""Scenes: a camera (orthographic or pinhole), one sphere and a list of lights, as data.

Conventions (also in the README)
--------------------------------
* Right-handed world: x right, y up, z towards the camera. The orthographic camera (the
  default) sits on +z and looks towards -z; the view direction (surface to camera) is
  ``(0, 0, 1)`` at every pixel.
* The orthographic image spans ``[-extent, extent]`` along its shorter axis; pixels are square,
  so a non-square image extends the longer axis. Pixel ``(row, col)`` has its centre at
  ``x = (col + 0.5 - width / 2) * s``, ``y = (height / 2 - row - 0.5) * s`` with
  ``s = 2 extent / min(width, height)``: row 0 is the top of the image (largest y).
* A pinhole camera (``"projection": "perspective"``) sits at ``position`` (default
  ``(0, 0, 5)``) looking at ``target`` (default the origin) with ``up`` (default +y) upwards
  in the image; ``fov`` (degrees) spans the shorter image axis (Mitsuba's ``fov_axis:
  "smaller"``). Pixel ``(row, col)``'s ray leaves the camera through
  ``forward + t ((col + 0.5 - width / 2) right + (height / 2 - row - 0.5) up') / (min(width,
  height) / 2)``, ``t = tan(fov / 2)``: the view direction changes across the image. A
  ``principal_px`` ``[x, y]`` (pixels, x right, y down) moves the principal point off the
  image centre: ``width / 2`` and ``height / 2`` above become its ``x`` and ``y``.
* ``camera.exposure`` (stops, default 0) scales what the image records: ``2**exposure``
  times the radiance leaving the sphere.
* Light positions are in world units. A point light delivers ``color * intensity / d^2`` to a
  surface point at distance ``d``; a directional light delivers ``color * irradiance``, and its
  ``direction`` points **from the surface towards the light**. A point light with an ``axis``
  (the way it faces) and a ``falloff`` is an LED: its intensity towards a point at angle
  ``theta`` from the axis is ``intensity * max(0, cos theta)^falloff`` (near-field photometric
  stereo's model; falloff 0 is isotropic).

A scene is written as JSON::

    {"camera": {"width": 256, "height": 256, "extent": 1.0, "exposure": 0.0},
     "sphere": {"center": [0, 0, 0], "radius": 1.0},
     "lights": [{"type": "point", "position": [2, 2, 4], "color": [1, 1, 1], "intensity": 20.0},
                {"type": "directional", "direction": [0.3, 0.5, 1.0], "color": [1, 1, 1],
                 "irradiance": 3.0}]}
"""

from __future__ import annotations

import dataclasses
import json
import math
import os
from typing import Any

import numpy as np

from .errors import FieldError, InputError
from .files import missing
from .jsonfile import load_json
from .scenechecks import MAX_FALLOFF, check_camera, check_light, check_scene, check_sphere
from .tracing import register_when_jax

__all__ = ["MAX_FALLOFF", "PROJECTIONS", "Camera", "Light", "Scene", "Sphere", "default_scene", "is_finite",
           "load_json", "load_scene", "parse_scene", "show_json"]

_MAX_PIXELS = 8192
#: The largest magnitude of any scene number: a point light's intensity over the square of its
#: distance, and every product of the render, stay within float32 (3.4e38) below it.
MAX_MAGNITUDE = 1e15


#: A camera's projections: orthographic (the default) or a pinhole.
PROJECTIONS = ("orthographic", "perspective")


@dataclasses.dataclass(frozen=True)
class Camera:
    """Orthographic camera on +z looking towards -z, or a pinhole (``projection="perspective"``
    at ``position`` looking at ``target``, ``fov`` degrees along the shorter image axis); see
    the module docstring."""

    width: int = 256
    height: int = 256
    extent: float = 1.0
    #: Exposure in stops: the image records ``2**exposure`` times the scene's radiance.
    exposure: float = 0.0
    projection: str = "orthographic"
    #: The pinhole's fields (None for the orthographic camera; a scene file's defaults:
    #: position (0, 0, 5), target the origin, up +y).
    fov: float | None = None
    position: tuple[float, float, float] | None = None
    target: tuple[float, float, float] | None = None
    up: tuple[float, float, float] | None = None
    #: The pinhole's principal point in pixels (x right, y down from the top-left corner);
    #: None: the image centre.
    principal_px: tuple[float, float] | None = None

    def __post_init__(self):
        for name in ("width", "height"):       # (static: concrete even while traced)
            v = getattr(self, name)
            if isinstance(v, bool) or not isinstance(v, (int, np.integer)) or v < 1:
                raise InputError(f"a camera's {name} is a whole number of pixels >= 1, got {v!r}")
        check_camera(self)       # extent, exposure, fov (pbrfit.scenechecks: concrete values only)

    @property
    def pixel_size(self) -> float:
        """World-space size of one (square) pixel of the orthographic camera."""
        return 2.0 * self.extent / min(self.width, self.height)

    def to_dict(self) -> dict[str, Any]:
        out = {"width": self.width, "height": self.height}
        if self.projection == "perspective":
            out.update(projection="perspective", fov=self.fov, position=list(self.position),
                       target=list(self.target), up=list(self.up))
            if self.principal_px is not None:
                out["principal_px"] = list(self.principal_px)
        else:
            out["extent"] = self.extent
        out["exposure"] = self.exposure
        return out


@dataclasses.dataclass(frozen=True)
class Sphere:
    """The sphere being measured, in world units."""

    center: tuple[float, float, float] = (0.0, 0.0, 0.0)
    radius: float = 1.0

    def __post_init__(self):
        check_sphere(self)       # a finite centre, a radius above 0


def _numbers(*fields) -> bool:
    """Whether every field given (not None) is a Python number or a tuple or list of them."""
    items = [x for f in fields if f is not None for x in (f if isinstance(f, (tuple, list)) else (f,))]
    return all(isinstance(x, (int, float)) and not isinstance(x, bool) for x in items)


@dataclasses.dataclass(frozen=True)
class Light:
    """A point light (``position``, ``intensity``) or a directional light (``direction``,
    ``irradiance``). ``color`` is linear RGB. ``direction`` points towards the light. Concrete
    values are checked as a scene file's are (:mod:`pbrfit.scenechecks`): ``intensity``,
    ``irradiance`` and ``falloff`` >= 0, ``color`` not negative, all finite."""

    type: str
    color: tuple[float, float, float] = (1.0, 1.0, 1.0)
    position: tuple[float, float, float] | None = None
    intensity: float | None = None
    direction: tuple[float, float, float] | None = None
    irradiance: float | None = None
    #: A point light's facing (unit vector, from the light outwards) and the exponent of its
    #: ``cos^falloff`` fall-off: an LED. None and 0: isotropic.
    axis: tuple[float, float, float] | None = None
    falloff: float | None = None

    def __post_init__(self):
        need = {"point": ("position", "intensity"), "directional": ("direction", "irradiance")}.get(self.type)
        if need is None:
            raise InputError(f"unknown light type {self.type!r}; use \"point\" or \"directional\"")
        given = [getattr(self, name) for name in need]
        absent = next((name for name, v in zip(need, given) if v is None), None)
        numbers = _numbers(self.color, self.position, self.intensity, self.direction, self.irradiance)
        # arrays, tracers or JAX's placeholders (a pytree being rebuilt, its leaves all None or all
        # placeholders) are not checked, but a field left out beside an array given is
        if absent and (numbers or any(isinstance(v, np.ndarray) for v in given)):
            raise InputError(f"a {self.type} light needs {absent}=...; pass it by keyword")
        if not numbers:
            return
        if len(self.color) != 3 or len(getattr(self, need[0])) != 3:
            raise InputError(f"a light's color and {need[0]} are 3 numbers each; pass them by keyword")
        for name in ("direction", "axis"):      # (as Scene.from_dict refuses them)
            if getattr(self, name) is not None and not any(getattr(self, name)):
                raise InputError(f"a light's {name} must not be the zero vector; pass the way it points")
        if self.axis is not None and self.falloff is None:
            object.__setattr__(self, "falloff", 1.0)        # an LED's default: cos^1
        check_light(self)        # finite, powers and falloff >= 0, colour not negative

    @property
    def power(self) -> tuple[float, float, float]:
        """``color * intensity`` (point) or ``color * irradiance`` (directional)."""
        scale = self.intensity if self.type == "point" else self.irradiance
        return tuple(c * scale for c in self.color)

    def to_dict(self) -> dict[str, Any]:
        if self.type == "point":
            led = {} if self.axis is None else {"axis": list(self.axis), "falloff": self.falloff}
            return {"type": "point", "position": list(self.position), "color": list(self.color),
                    "intensity": self.intensity, **led}
        return {"type": "directional", "direction": list(self.direction),
                "color": list(self.color), "irradiance": self.irradiance}


@dataclasses.dataclass(frozen=True)
class Scene:
    """Camera, sphere and lights. Build one with :func:`default_scene`, :func:`load_scene` or
    :meth:`Scene.from_dict`; all three validate their input, and so does ``Scene(camera,
    sphere, lights)``: a point light inside the sphere is refused, and a light that reaches no
    point of the sphere the camera sees (behind it) beside others that do is an
    :class:`~pbrfit.errors.InputWarning` (the scene still renders)."""

    camera: Camera
    sphere: Sphere
    lights: tuple[Light, ...]

    def __post_init__(self):
        check_scene(self)

    @property
    def shape(self) -> tuple[int, int]:
        """Image shape ``(height, width)``."""
        return (self.camera.height, self.camera.width)

    def with_size(self, width: int, height: int | None = None) -> Scene:
        """The same scene seen by a camera of another resolution (same extent)."""
        height = width if height is None else height
        camera = dataclasses.replace(self.camera, width=int(width), height=int(height))
        return Scene.from_dict({**self.to_dict(), "camera": camera.to_dict()})

    def to_dict(self) -> dict[str, Any]:
        return {
            "camera": self.camera.to_dict(),
            "sphere": {"center": list(self.sphere.center), "radius": self.sphere.radius},
            "lights": [light.to_dict() for light in self.lights],
        }

    @classmethod
    def from_dict(cls, data: Any, source: str = "scene") -> Scene:
        """Validate a parsed JSON scene; every problem raises :class:`InputError`."""
        return parse_scene(data, source)


def default_scene(width: int = 256, height: int | None = None) -> Scene:
    """The built-in scene: the unit sphere filling a square image, lit by three white point
    lights in front of it, all of whose highlights fall on the visible hemisphere:

    * key light, upper right: position (2, 2, 4), intensity 16;
    * fill light, left: position (-3, 0.5, 3), intensity 8;
    * low light, below: position (0.5, -2.5, 3), intensity 6.
    """
    height = width if height is None else height
    return Scene.from_dict({
        "camera": {"width": width, "height": height, "extent": 1.0},
        "sphere": {"center": [0.0, 0.0, 0.0], "radius": 1.0},
        "lights": [
            {"type": "point", "position": [2.0, 2.0, 4.0], "color": [1, 1, 1], "intensity": 16.0},
            {"type": "point", "position": [-3.0, 0.5, 3.0], "color": [1, 1, 1], "intensity": 8.0},
            {"type": "point", "position": [0.5, -2.5, 3.0], "color": [1, 1, 1], "intensity": 6.0},
        ],
    }, "default scene")


def load_scene(path: str | os.PathLike | None) -> Scene:
    """Read and validate a scene JSON file; ``None`` gives :func:`default_scene`."""
    if path is None:
        return default_scene()
    path = os.fspath(path)
    try:
        with open(path, encoding="utf-8-sig") as f:   # -sig: a byte-order mark is dropped
            text = f.read()
    except (OSError, UnicodeDecodeError) as e:
        if not os.path.exists(path):
            raise missing(path, "scene file") from None
        raise InputError(f"cannot read scene file {path} ({e}); pass a readable UTF-8 JSON file") from None
    try:
        data = load_json(text, path)
    except json.JSONDecodeError as e:
        raise InputError(f"scene file {path} is not valid JSON (line {e.lineno}, column {e.colno}: "
                         f"{e.msg}); fix the syntax") from None
    return parse_scene(data, path)


# --- validation ---------------------------------------------------------------------------

def is_finite(value) -> bool:
    """``math.isfinite`` that also says False for an integer too large for a float (10**400)."""
    try:
        return math.isfinite(value)
    except OverflowError:
        return False


def show_json(value) -> str:
    """A value as it would appear in the JSON file, cut short if long."""
    text = json.dumps(value, default=repr)
    return text if len(text) <= 40 else text[:37] + "..."


class _Fields:
    """Reads typed fields of one JSON object, naming the field in every error."""

    def __init__(self, data: Any, where: str, source: str, allowed: set[str]):
        self.where, self.source = where, source
        if not isinstance(data, dict):
            self.fail(f"{where} must be a JSON object, got {type(data).__name__}")
        unknown = sorted(set(data) - allowed)
        if unknown:
            self.fail(f"{where} has unknown field {unknown[0]!r}; allowed: {', '.join(sorted(allowed))}")
        self.data = data

    def fail(self, msg: str):
        raise InputError(f"{self.source}: {msg}")

    def name(self, key: str) -> str:
        return f"{self.where}.{key}" if self.where != "scene" else key

    def number(self, key: str, default=None, *, positive=False, integer=False):
        if key not in self.data:
            if default is None:
                self.fail(f"missing field {self.name(key)}; add it")
            return default
        value = self.data[key]
        kind = "an integer" if integer else "a number"
        if isinstance(value, bool) or not isinstance(value, (int, float)):
            self.fail(f"{self.name(key)} must be {kind}, got {show_json(value)}")
        if not is_finite(value):
            self.fail(f"{self.name(key)} must be finite, got {show_json(value)}")
        if integer and not float(value).is_integer():
            self.fail(f"{self.name(key)} must be {kind}, got {show_json(value)}")
        if positive and value <= 0:
            self.fail(f"{self.name(key)} must be > 0, got {value:g}")
        if abs(value) > MAX_MAGNITUDE:
            self.fail(f"{self.name(key)} is {value:g}, beyond the {MAX_MAGNITUDE:g} pbrfit renders in float32; "
                      "use smaller units")
        return int(value) if integer else float(value)

    def vector(self, key: str, default=None, *, nonzero=False):
        if key not in self.data:
            if default is None:
                self.fail(f"missing field {self.name(key)}; add it as [x, y, z]")
            return default
        value = self.data[key]
        if (not isinstance(value, list) or len(value) != 3 or any(
                isinstance(v, bool) or not isinstance(v, (int, float)) or not is_finite(v)
                for v in value)):
            self.fail(f"{self.name(key)} must be a list of 3 finite numbers, got {show_json(value)}")
        if nonzero and not any(value):
            self.fail(f"{self.name(key)} must not be the zero vector")
        if max(abs(v) for v in value) > MAX_MAGNITUDE:
            self.fail(f"{self.name(key)} has a component beyond the {MAX_MAGNITUDE:g} pbrfit renders in float32, "
                      f"got {show_json(value)}; use smaller units")
        return tuple(float(v) for v in value)


def parse_scene(data: Any, source: str) -> Scene:
    """Validate a parsed JSON scene (``source`` names it in errors): :meth:`Scene.from_dict`."""
    top = _Fields(data, "scene", source, {"camera", "sphere", "lights"})
    sph = _Fields(data.get("sphere", {}), "sphere", source, {"center", "radius"})
    sphere = built(source, "sphere.", Sphere, sph.vector("center", (0.0, 0.0, 0.0)), sph.number("radius", 1.0))
    camera = _camera(data.get("camera", {}), source, sphere)
    exposure = camera.exposure

    if "lights" not in data:
        top.fail("missing field lights; add a list with at least one light")
    raw_lights = data["lights"]
    if isinstance(raw_lights, dict):
        top.fail("lights must be a list of lights, got one object; wrap it in [ ]")
    if not isinstance(raw_lights, list) or not raw_lights:
        top.fail("lights must be a non-empty list of lights; add at least one light")
    lights = []
    for i, raw in enumerate(raw_lights):
        where = f"lights[{i}]"
        if not isinstance(raw, dict):
            top.fail(f"{where} must be a JSON object like {{\"type\": \"point\", ...}}, got {show_json(raw)}")
        if "type" not in raw:
            top.fail(f"missing field {where}.type; add \"type\": \"point\" or \"directional\"")
        kind = raw["type"]
        if kind == "point":
            f = _Fields(raw, where, source, {"type", "position", "color", "intensity", "axis", "falloff"})
            position = f.vector("position")
            axis, falloff = None, None
            if "axis" in raw or "falloff" in raw:
                if "axis" not in raw:
                    f.fail(f"{where}.falloff needs {where}.axis, the way the LED faces; add it as [x, y, z]")
                axis = _unit(f.vector("axis", nonzero=True))
                falloff = f.number("falloff", 1.0)
            lights.append(built(source, f"{where}.", Light, "point", f.vector("color", (1.0, 1.0, 1.0)),
                                position=position, intensity=f.number("intensity"), axis=axis, falloff=falloff))
        elif kind == "directional":
            f = _Fields(raw, where, source, {"type", "direction", "color", "irradiance"})
            lights.append(built(source, f"{where}.", Light, "directional", f.vector("color", (1.0, 1.0, 1.0)),
                                direction=_unit(f.vector("direction", nonzero=True)),
                                irradiance=f.number("irradiance")))
        else:
            top.fail(f"{where}.type must be \"point\" or \"directional\", got {show_json(kind)}")
    _check_gain(source, exposure, lights)
    return built(source, "", Scene, camera, sphere, tuple(lights))


def built(source: str, where: str, cls, *args, **kwargs):
    """``cls(*args, **kwargs)``, a :class:`~pbrfit.errors.FieldError` of its checks named where
    the file ``source`` holds the field (``where`` + its field: ``lights[0].intensity``)."""
    try:
        return cls(*args, **kwargs)
    except FieldError as e:
        raise InputError(f"{source}: {where}{e.field} {e.problem}") from None


def _unit(v) -> tuple[float, float, float]:
    """``v`` over its length (scaled first, so that a tiny vector's norm does not underflow)."""
    d = np.asarray(v, np.float64)
    d = d / np.abs(d).max()
    return tuple(float(x) for x in d / np.linalg.norm(d))


def _camera(data: Any, source: str, sphere: Sphere) -> Camera:
    """The camera of a scene JSON, checked field by field."""
    projection = data.get("projection", "orthographic") if isinstance(data, dict) else "orthographic"
    if projection not in PROJECTIONS:
        raise InputError(f"{source}: camera.projection must be \"orthographic\" or \"perspective\", got "
                         f"{show_json(projection)}")
    if projection == "perspective" and "extent" in data:
        raise InputError(f"{source}: camera.extent is the orthographic camera's; a perspective camera takes fov "
                         "(degrees): drop extent")
    fields = {"width", "height", "exposure", "projection"}
    fields |= {"fov", "position", "target", "up", "principal_px"} if projection == "perspective" else {"extent"}
    cam = _Fields(data, "camera", source, fields)
    width = cam.number("width", 256, positive=True, integer=True)
    height = cam.number("height", width, positive=True, integer=True)
    if max(width, height) > _MAX_PIXELS:
        cam.fail(f"camera size {width}x{height} is larger than {_MAX_PIXELS} pixels on a side; use a smaller image")
    exposure = cam.number("exposure", 0.0)
    if projection == "orthographic":
        return built(source, "camera.", Camera, width, height, cam.number("extent", 1.0), exposure)
    fov = cam.number("fov")
    position, target = cam.vector("position", (0.0, 0.0, 5.0)), cam.vector("target", (0.0, 0.0, 0.0))
    up = cam.vector("up", (0.0, 1.0, 0.0), nonzero=True)
    forward = np.subtract(target, position)
    if not np.any(forward):
        cam.fail("camera.target is the camera's position; look at a point away from it")
    if np.linalg.norm(np.cross(forward / np.linalg.norm(forward), _unit(up))) < 1e-6:
        across = [0, 0, 1] if abs(_unit(forward)[2]) < 0.9 else [0, 1, 0]    # (one that is not along it)
        cam.fail(f"camera.up {list(up)} is along the viewing direction; give a direction across it (e.g. {across})")
    distance = math.dist(position, sphere.center)
    if distance <= sphere.radius:
        cam.fail(f"camera.position {list(position)} is inside the sphere (distance {distance:g} <= radius "
                 f"{sphere.radius:g}); move the camera outside it")
    principal = data.get("principal_px")
    if principal is not None:
        if not (isinstance(principal, list) and len(principal) == 2 and all(
                isinstance(v, (int, float)) and not isinstance(v, bool) and is_finite(v) for v in principal)):
            cam.fail(f"camera.principal_px must be [x, y], two finite numbers of pixels, got {show_json(principal)}")
        principal = (float(principal[0]), float(principal[1]))
    return built(source, "camera.", Camera, width, height, 1.0, exposure, "perspective", fov, position, target, up,
                 principal)


def _check_gain(source: str, exposure: float, lights: list[Light]) -> None:
    """The image records ``2**exposure`` times each light's power: refuse a product float32
    cannot fit through (its squares overflow beyond about 1e19), naming the exposure."""
    for i, light in enumerate(lights):
        gain = 2.0 ** exposure * max(light.power)
        if gain > MAX_MAGNITUDE:
            raise InputError(f"{source}: camera.exposure {exposure:g} stops times lights[{i}]'s power is "
                             f"{gain:.3g}, beyond the {MAX_MAGNITUDE:g} pbrfit renders in float32; exposure is in "
                             "stops (2**exposure), not a linear gain: lower it")


# the scene as a JAX pytree (pbrfit.tracing): numbers are leaves, what fixes shapes is static
register_when_jax(Camera, ["extent", "exposure", "fov", "position", "target", "up"],
                  ["width", "height", "projection", "principal_px"])
register_when_jax(Sphere, ["center", "radius"], [])
register_when_jax(Light, ["color", "position", "intensity", "direction", "irradiance", "axis", "falloff"],
                  ["type"])
register_when_jax(Scene, ["camera", "sphere", "lights"], [])
