"""Where the camera's rays meet the sphere, and the light paths there.

The orthographic camera of :mod:`pbrfit.scene` looks along -z: the view direction (surface to
camera) is ``(0, 0, 1)`` at every pixel, and pixel ``(row, col)`` has its centre at
``x = (col + 0.5 - width / 2) s``, ``y = (height / 2 - row - 0.5) s`` (row 0 at the top).
The pinhole camera casts a ray from its position through each pixel centre (the scene's
module docstring); the view direction is the ray's reversed, pixel by pixel.
A supersampled pixel (:func:`subpixel_geometry`) is the mean of ``S x S`` rays on a regular grid
inside its square (a box filter: the area average a camera's pixel records); a ray that
misses the sphere adds 0. A light's direction points from the surface towards the light. Nothing here depends on the
material: :mod:`pbrfit.shading` turns an :class:`Incidence` into radiance.
"""

from __future__ import annotations

from typing import NamedTuple

import jax
import jax.numpy as jnp
import numpy as np

from .aot import kept, padded_rows, padded_size
from .errors import InputError
from .normals import normal_geometry_arrays
from .scene import Light, Scene
from .tracing import register_pending

register_pending()     # the scene and the material as pytrees, now that JAX is here (pbrfit.tracing)

__all__ = ["ISOTROPIC_AXIS", "Incidence", "LightArrays", "PixelGeometry", "camera_frame", "dot3", "incidence",
           "incidence_at", "incidence_host", "incidence_kept", "incidence_views", "led_falloff", "light_arrays",
           "pixel_geometry", "pixel_mean", "principal_point", "safe_normalize", "stacked_lights", "subpixel_geometry",
           "surface_geometry", "traced_geometry", "traced_lights", "views_lights"]


class PixelGeometry(NamedTuple):
    """Where each pixel's camera ray meets the sphere: unit ``normal`` and ``position``
    (``(H, W, 3)`` float32, world units), ``mask`` (``(H, W)`` bool, True on the sphere) and,
    for a pinhole camera, the unit ``view`` direction towards the camera (``(H, W, 3)``; None
    for the orthographic camera, whose view is ``(0, 0, 1)`` everywhere)."""

    normal: np.ndarray
    position: np.ndarray
    mask: np.ndarray
    view: np.ndarray | None = None


class LightArrays(NamedTuple):
    """A scene's lights as arrays, so new light values never recompile: ``vector`` is a point
    light's position or a directional light's unit direction (``(L, 3)``), ``power`` is
    ``color * intensity`` or ``color * irradiance`` (``(L, 3)``), ``is_point`` is 1 or 0 (``(L,)``);
    when any light is an LED, its unit ``axis`` ``(L, 3)`` and ``falloff`` ``(L,)`` (0: isotropic)."""

    vector: np.ndarray
    power: np.ndarray
    is_point: np.ndarray
    axis: np.ndarray | None = None
    falloff: np.ndarray | None = None


def pixel_geometry(scene: Scene, dtype=np.float32, offset=(0.0, 0.0)) -> PixelGeometry:
    """Intersect the camera rays with the sphere (computed in float64, returned as ``dtype``),
    through the pixel centres or ``offset`` (right, down; in pixels) from them."""
    cam, sph = scene.camera, scene.sphere
    if cam.projection == "perspective":
        return _pinhole_geometry(scene, dtype, offset)
    s = cam.pixel_size
    x = (np.arange(cam.width) + 0.5 + offset[0] - cam.width / 2) * s
    y = (cam.height / 2 - np.arange(cam.height) - 0.5 - offset[1]) * s
    xx, yy = np.meshgrid(x, y)
    cx, cy, cz = sph.center
    dx, dy = (xx - cx) / sph.radius, (yy - cy) / sph.radius
    r2 = dx * dx + dy * dy
    mask = r2 < 1.0
    dz = np.sqrt(np.clip(1.0 - r2, 0.0, None))
    normal = np.where(mask[..., None], np.stack([dx, dy, dz], -1), np.array([0.0, 0.0, 1.0]))
    position = np.array(sph.center) + sph.radius * normal
    return PixelGeometry(normal.astype(dtype), position.astype(dtype), mask)


def surface_geometry(scene: Scene, normals, depth=None, dtype=np.float32) -> PixelGeometry:
    """:func:`pixel_geometry` of a known surface instead of the sphere: the unit normals of a
    :class:`~pbrfit.normals.NormalMap` (camera coordinates), at world ``z`` from ``depth``
    (:func:`~pbrfit.normals.normal_geometry_arrays`); ``mask`` is where the map is valid."""
    normal, position, mask = normal_geometry_arrays(scene, normals, depth)
    return PixelGeometry(normal.astype(dtype), position.astype(dtype), mask)


def camera_frame(camera):
    """A pinhole camera's unit ``forward``, ``right`` and ``up`` vectors (world, float64):
    right-handed, ``up`` the component of the camera's ``up`` across ``forward``."""
    forward = np.subtract(camera.target, camera.position).astype(np.float64)
    forward /= np.linalg.norm(forward)
    right = np.cross(forward, camera.up)
    right /= np.linalg.norm(right)
    return forward, right, np.cross(right, forward)


def principal_point(camera) -> tuple[float, float]:
    """A pinhole's principal point in pixels (x right, y down): its own, or the image centre."""
    return (camera.width / 2, camera.height / 2) if camera.principal_px is None else camera.principal_px


def _pinhole_geometry(scene: Scene, dtype, offset) -> PixelGeometry:
    """:func:`pixel_geometry` of the pinhole camera: the first hit of each pixel's ray."""
    cam, sph = scene.camera, scene.sphere
    forward, right, up = camera_frame(cam)
    t = np.tan(np.radians(cam.fov) / 2.0) / (min(cam.width, cam.height) / 2.0)
    px, py = principal_point(cam)
    x = (np.arange(cam.width) + 0.5 + offset[0] - px) * t
    y = (py - np.arange(cam.height) - 0.5 - offset[1]) * t
    xx, yy = np.meshgrid(x, y)
    d = forward + xx[..., None] * right + yy[..., None] * up
    d /= np.linalg.norm(d, axis=-1, keepdims=True)
    oc = np.subtract(cam.position, sph.center)
    b = d @ oc                                       # ray o + s d meets |p - c| = R where
    disc = b * b - (oc @ oc - sph.radius ** 2)       # s^2 + 2 b s + |oc|^2 - R^2 = 0
    s = -b - np.sqrt(np.clip(disc, 0.0, None))
    mask = (disc > 0) & (s > 0)
    hit = np.asarray(cam.position) + s[..., None] * d
    normal = np.where(mask[..., None], (hit - np.asarray(sph.center)) / sph.radius, np.array([0.0, 0.0, 1.0]))
    normal /= np.linalg.norm(normal, axis=-1, keepdims=True)
    position = np.array(sph.center) + sph.radius * normal
    return PixelGeometry(normal.astype(dtype), position.astype(dtype), mask, (-d).astype(dtype))


def subpixel_geometry(scene: Scene, supersample: int, dtype=np.float32) -> PixelGeometry:
    """:func:`pixel_geometry` of ``supersample x supersample`` rays per pixel, at the centres of
    a regular grid of sub-squares (row-major): ``normal``, ``position`` ``(H, W, S*S, 3)`` and
    ``mask`` ``(H, W, S*S)``, True where a ray meets the sphere. ``supersample=1`` is the centre."""
    steps = (np.arange(supersample) + 0.5) / supersample - 0.5
    rays = [pixel_geometry(scene, dtype, (dx, dy)) for dy in steps for dx in steps]
    return PixelGeometry(*(None if part[0] is None else np.stack(part, 2) for part in zip(*rays)))


def pixel_mean(values, n_pixels: int):
    """The mean over each pixel's rays of ``values`` ``(..., n_pixels * S)`` whose last axis holds
    the ``S`` rays of pixel 0, then of pixel 1, ...: ``(..., n_pixels)`` (the values themselves
    when ``S = 1``)."""
    rays = values.shape[-1] // n_pixels
    if rays == 1:
        return values
    return jnp.mean(values.reshape(*values.shape[:-1], n_pixels, rays), -1)


#: The axis a plain light gets beside an LED in :class:`LightArrays` (with falloff 0 it is unused).
ISOTROPIC_AXIS = (0.0, 0.0, -1.0)


def light_arrays(scene: Scene) -> LightArrays:
    """The scene's lights packed as :class:`LightArrays` (float32). The camera's exposure is
    folded into ``power`` (the image records ``2**exposure`` times the radiance, and radiance
    is linear in every light's power)."""
    if not scene.lights:
        raise InputError("the scene has no lights, so nothing lights the sphere; add one (Light(...), or "
                         "\"lights\" in a scene file)")
    vector = [l.position if l.type == "point" else l.direction for l in scene.lights]
    gain = 2.0 ** scene.camera.exposure
    with np.errstate(over="ignore"):    # a power beyond float32 becomes inf: render() refuses it by name
        power = (np.asarray([l.power for l in scene.lights]) * gain).astype(np.float32)
    is_point = np.asarray([l.type == "point" for l in scene.lights], np.float32)
    if all(l.axis is None for l in scene.lights):
        return LightArrays(np.asarray(vector, np.float32), power, is_point)
    axis = np.asarray([ISOTROPIC_AXIS if l.axis is None else l.axis for l in scene.lights], np.float64)
    # unit length, as traced_lights makes it: a Light built by hand (or dataclasses.replace) may
    # carry any length, and the falloff's cosine would be raised to it
    axis = (axis / np.maximum(np.linalg.norm(axis, axis=-1, keepdims=True), 1e-12)).astype(np.float32)
    falloff = np.asarray([0.0 if l.axis is None else l.falloff for l in scene.lights], np.float32)
    return LightArrays(np.asarray(vector, np.float32), power, is_point, axis, falloff)


def dot3(a, b):
    """The dot product of 3-vectors along the last axis, written out: XLA's CPU reduction over
    a minor axis of length 3 made :func:`incidence` ~8x slower."""
    return a[..., 0] * b[..., 0] + a[..., 1] * b[..., 1] + a[..., 2] * b[..., 2]


def safe_normalize(x):
    """``x`` over its length along the last axis (a zero vector stays finite)."""
    return x / jnp.sqrt(jnp.maximum(dot3(x, x), 1e-24))[..., None]


class Incidence(NamedTuple):
    """Everything about the light paths that does not depend on the material, per surface
    point and light (shape ``(..., L)``): the clamped cosines ``n_dot_v``, ``n_dot_l``,
    ``n_dot_h``, ``h_dot_v``, the half vector's ``sin2_h = 1 - (n.h)^2`` and the incoming
    ``radiance`` (``(..., L, 3)``).

    ``sin2_h`` is ``|n x h|^2 / (|n x h|^2 + (n.h)^2)``, from the cross product, where
    ``1 - (n.h)^2`` would cancel: at a sharp highlight's peak float32 rounds ``n.h`` by 6e-8, the
    size of GGX's ``alpha^2`` there (:func:`pbrfit.brdf.ndf_ggx`); the cross product keeps it to
    about 1e-10 (and the quotient is the sine's square for vectors of any length). It is 1
    where ``n.h <= 0``, as the clamped ``n.h = 0`` is. A fit's padded incidence
    (:func:`pbrfit.fitting.schedule.padded_incidence`) carries no ``n_dot_h`` (``None``): its
    shading terms take ``sin2_h`` only."""

    n_dot_v: jax.Array
    n_dot_l: jax.Array
    n_dot_h: jax.Array | None
    h_dot_v: jax.Array
    sin2_h: jax.Array
    radiance: jax.Array


@jax.jit
def incidence(normal, position, lights: LightArrays, view=None) -> Incidence:
    """Directions and radiance of every light at surface points ``(..., 3)``.

    The view direction is ``view`` ``(..., 3)`` (a pinhole camera's), or ``(0, 0, 1)``; a point
    light's radiance is ``color * intensity / d^2`` (times ``max(0, cos)^falloff`` of the angle
    from an LED's axis), a directional light's ``color * irradiance``.
    """
    n = normal[..., None, :]                                     # (..., 1, 3)
    to_light = jnp.where(lights.is_point[:, None] > 0,
                         lights.vector - position[..., None, :],  # point: towards its position
                         lights.vector)                           # directional: its direction
    d2 = dot3(to_light, to_light)                                # (..., L)
    l = safe_normalize(to_light)
    spread = jnp.where(lights.is_point > 0, 1.0 / d2, 1.0)
    if lights.falloff is not None:
        spread = spread * led_falloff(-dot3(l, lights.axis), lights.falloff)
    radiance = lights.power * spread[..., None]
    if view is None:
        v = jnp.array([0.0, 0.0, 1.0], dtype=l.dtype)
        h = safe_normalize(v + l)
        n_dot_v, h_dot_v = jnp.broadcast_to(jnp.clip(n[..., 2], 0.0, 1.0), d2.shape), h[..., 2]
    else:
        v = view[..., None, :]
        h = safe_normalize(v + l)
        n_dot_v, h_dot_v = jnp.clip(dot3(n, v), 0.0, 1.0), dot3(h, v)
    n_dot_h, n_cross_h = dot3(n, h), jnp.cross(n, h)
    cross2, facing = dot3(n_cross_h, n_cross_h), n_dot_h > 0
    return Incidence(n_dot_v=jnp.broadcast_to(n_dot_v, d2.shape),
                     n_dot_l=jnp.clip(dot3(n, l), 0.0, 1.0),
                     n_dot_h=jnp.clip(n_dot_h, 0.0, 1.0),
                     h_dot_v=jnp.clip(h_dot_v, 0.0, 1.0),
                     sin2_h=jnp.where(facing, cross2 / jnp.where(facing, cross2 + jnp.square(n_dot_h), 1.0), 1.0),
                     radiance=radiance)


def led_falloff(cos_axis, falloff):
    """An LED's relative intensity ``max(0, cos_axis)^falloff`` towards a point at ``cos_axis``
    from its axis; ``falloff`` 0 is isotropic (1 everywhere, behind the LED too). Safe to
    differentiate (no ``0^0``, no power of a negative)."""
    lit = cos_axis > 0
    base = jnp.where(lit, cos_axis, 1.0)
    return jnp.where(falloff > 0, jnp.where(lit, base ** falloff, 0.0), 1.0)


#: :func:`incidence` as the host calls it: from a program kept between runs when the command
#: line asks (:mod:`pbrfit.aot`).
incidence_kept = kept(incidence, "geometry.incidence")


def incidence_host(normal, position, lights: LightArrays, view=None) -> Incidence:
    """:func:`incidence` of host arrays ``(N, 3)``, as NumPy arrays, from the kept program of
    :func:`pbrfit.aot.padded_size` ``(N)`` points (the padding, zero vectors, cut off again):
    another number of pixels mostly reuses a compiled program."""
    n = len(normal)
    size = padded_size(n)
    inc = incidence_kept(padded_rows(normal, size), padded_rows(position, size), lights,
                         None if view is None else padded_rows(view, size))
    return Incidence(*(np.asarray(x)[:n] for x in inc))


def stacked_lights(per_view) -> LightArrays:
    """The :class:`LightArrays` of several views (each of the same number of lights) stacked
    along a first axis; where some views have an LED, the others' lights get the defaults
    :func:`light_arrays` gives a plain light (:data:`ISOTROPIC_AXIS`, falloff 0)."""
    if any(la.axis is not None for la in per_view):
        per_view = [la if la.axis is not None else la._replace(
            axis=np.tile(np.asarray(ISOTROPIC_AXIS, la.vector.dtype), (len(la.vector), 1)),
            falloff=np.zeros(len(la.vector), la.vector.dtype)) for la in per_view]
    return jax.tree_util.tree_map(lambda *a: np.stack(a), *per_view)


# what a view without lights gets, and what pads a view with fewer lights than others
_DARK = Light("directional", (0.0, 0.0, 0.0), direction=(0.0, 0.0, 1.0), irradiance=0.0)


def views_lights(scene: Scene, lights_per_view, dtype: str = "float32") -> LightArrays:
    """:func:`stacked_lights` of several views' lights in ``scene`` (each view a sequence of
    :class:`~pbrfit.scene.Light`), each padded with dark lights to the most any view has, in
    ``dtype``: ``(V, L, ...)``, what :func:`incidence_views` takes."""
    count = max(1, max(len(lights) for lights in lights_per_view))

    def padded(lights):
        arrays = light_arrays(Scene(scene.camera, scene.sphere, tuple(lights) + (_DARK,) * (count - len(lights))))
        return arrays._replace(**{k: np.asarray(x, dtype) for k, x in arrays._asdict().items() if x is not None})
    return stacked_lights([padded(lights) for lights in lights_per_view])


@jax.jit
def _incidence_of_rows(normal, position, lights: LightArrays, view, rows) -> Incidence:
    def take(x):
        return None if x is None else x[rows]
    return jax.vmap(incidence)(take(normal), take(position), lights, take(view))


@jax.jit
def _incidence_of_all(normal, position, lights: LightArrays, view) -> Incidence:
    return jax.vmap(incidence, in_axes=(None, None, 0, None))(normal, position, lights, view)


#: :func:`incidence_views`' programs, kept between runs when the command line asks: each view's
#: rows of the points, or all of them for every view (a gather of 96 views' 16 k points took
#: 31-45 ms, the points broadcast 14).
incidence_rows_kept = kept(_incidence_of_rows, "geometry.incidence_views")
incidence_all_kept = kept(_incidence_of_all, "geometry.incidence_all_views")


def incidence_views(normal, position, lights: LightArrays, view=None, rows=None) -> Incidence:
    """:func:`incidence` for each of ``V`` views at once, from one kept program: at the surface
    points ``normal``, ``position`` ``(N, 3)`` (``view``: a pinhole camera's directions), or at
    each view's ``rows`` of them (a list of ``V`` index arrays), under that view's lights
    (``lights`` :func:`stacked_lights`, ``(V, L, ...)``). Returns NumPy arrays ``(V, M, L)``,
    ``M`` being ``N`` or the most rows of any view (a view's rows past its own are padding).
    A dense dataset's 96 views of 16k points: 14 ms with every point in every view (broadcast;
    gathered by rows, 31-45 ms), where a call per view and the concatenation of their outputs
    took 64 ms. The views are padded (with dark ones) to one of
    eight counts per octave, so that a held-out split mostly runs the program compiled."""
    n_views = len(lights.vector)
    count = len(normal) if rows is None else max(len(r) for r in rows)
    size, views = padded_size(len(normal)), padded_size(n_views, least=1)
    lights = jax.tree_util.tree_map(lambda x: padded_rows(x, views), lights)    # dark views: power 0
    points = (padded_rows(normal, size), padded_rows(position, size), lights,
              None if view is None else padded_rows(view, size))
    if rows is None:
        inc = incidence_all_kept(*points)
    else:
        index = np.zeros((views, padded_size(count)), np.int32)
        for v, r in enumerate(rows):
            index[v, :len(r)] = r
        inc = incidence_rows_kept(*points, index)
    return Incidence(*(np.asarray(x)[:n_views, :count] for x in inc))


def incidence_at(geom: PixelGeometry, idx, lights: LightArrays, program=incidence_host) -> Incidence:
    """:func:`incidence` at the pixels ``idx`` (flat indices of ``H x W``) of ``geom``, or at
    all their rays for a :func:`subpixel_geometry` (pixel after pixel; a ray that misses the
    sphere gets zero radiance), through ``program`` (:func:`incidence_host`, or
    :func:`incidence` itself where the lights are traced)."""
    h, w = geom.mask.shape[:2]

    def take(x):
        return None if x is None else x.reshape(h * w, -1, 3)[idx].reshape(-1, 3)

    inc = program(take(geom.normal), take(geom.position), lights, take(geom.view))
    if geom.mask.ndim == 2:
        return inc
    hit = geom.mask.reshape(h * w, -1)[idx].reshape(-1, 1, 1)
    return inc._replace(radiance=np.asarray(inc.radiance) * hit.astype(np.asarray(inc.radiance).dtype))


# --- the same, traced: every number of the scene may be a JAX tracer (pbrfit.tracing) ----------

def traced_geometry(scene: Scene) -> PixelGeometry:
    """:func:`pixel_geometry` in JAX, differentiable in the camera's extent and the sphere's
    centre and radius (the image size is static). Off the sphere the normal is ``(0, 0, 1)``
    and the square root is taken of 0, so that no NaN reaches a gradient through ``where``."""
    cam, sph = scene.camera, scene.sphere
    if cam.projection == "perspective":
        return _traced_pinhole(scene)
    s = 2.0 * jnp.asarray(cam.extent) / min(cam.width, cam.height)
    x = (jnp.arange(cam.width) + 0.5 - cam.width / 2) * s
    y = (cam.height / 2 - jnp.arange(cam.height) - 0.5) * s
    xx, yy = jnp.meshgrid(x, y)
    center = jnp.asarray(sph.center)
    dx, dy = (xx - center[0]) / sph.radius, (yy - center[1]) / sph.radius
    r2 = dx * dx + dy * dy
    mask = r2 < 1.0
    dz = jnp.sqrt(jnp.where(mask, 1.0 - r2, 1.0))
    normal = jnp.where(mask[..., None], jnp.stack([dx, dy, dz], -1), jnp.array([0.0, 0.0, 1.0], dz.dtype))
    return PixelGeometry(normal, center + sph.radius * normal, mask)


def _traced_pinhole(scene: Scene) -> PixelGeometry:
    """:func:`traced_geometry` of the pinhole camera, differentiable in its position, target,
    up and fov too; a ray that misses takes the discriminant 0 (no NaN in a gradient)."""
    cam, sph = scene.camera, scene.sphere
    o, center = jnp.asarray(cam.position), jnp.asarray(sph.center)
    forward = safe_normalize(jnp.asarray(cam.target) - o)
    right = safe_normalize(jnp.cross(forward, jnp.asarray(cam.up)))
    up = jnp.cross(right, forward)
    t = jnp.tan(jnp.radians(jnp.asarray(cam.fov)) / 2.0) / (min(cam.width, cam.height) / 2.0)
    px, py = principal_point(cam)
    x = (jnp.arange(cam.width) + 0.5 - px) * t
    y = (py - jnp.arange(cam.height) - 0.5) * t
    xx, yy = jnp.meshgrid(x, y)
    d = safe_normalize(forward + xx[..., None] * right + yy[..., None] * up)
    oc = o - center
    b = d @ oc
    disc = b * b - (oc @ oc - sph.radius ** 2)
    s = -b - jnp.sqrt(jnp.where(disc > 0, disc, 0.0))
    mask = (disc > 0) & (s > 0)
    normal = jnp.where(mask[..., None], (o + s[..., None] * d - center) / sph.radius,
                       jnp.array([0.0, 0.0, 1.0], d.dtype))
    return PixelGeometry(normal, center + sph.radius * normal, mask, -d)


def traced_lights(scene: Scene) -> LightArrays:
    """:func:`light_arrays` in JAX: each light's position or direction, colour, intensity or
    irradiance and the camera's exposure may be traced (the light types are static)."""
    vector = jnp.stack([jnp.asarray(l.position if l.type == "point" else l.direction) for l in scene.lights])
    power = jnp.stack([jnp.asarray(l.color) * (l.intensity if l.type == "point" else l.irradiance)
                       for l in scene.lights])
    gain = 2.0 ** jnp.asarray(scene.camera.exposure)
    is_point = np.asarray([l.type == "point" for l in scene.lights], np.float32)
    if all(l.axis is None for l in scene.lights):
        return LightArrays(vector, power * gain, is_point)
    axis = jnp.stack([jnp.asarray(ISOTROPIC_AXIS if l.axis is None else l.axis) for l in scene.lights])
    falloff = jnp.stack([jnp.asarray(0.0 if l.axis is None else l.falloff) for l in scene.lights])
    return LightArrays(vector, power * gain, is_point, safe_normalize(axis), falloff)
