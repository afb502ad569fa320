"""Images, scene and mask -> the samples a fit sees, with every input check made once.

A sample is one sphere pixel of one image: its linear target radiance ``(3,)``, a 0/1 weight
per channel ``(3,)`` (0 for a masked-out pixel's channels and for a clipped channel: the
pixel's other channels are fitted) and the :class:`~pbrfit.geometry.Incidence` of every light
there.
Single images (:func:`image_samples`) and photograph datasets (:mod:`pbrfit.photos`) both end
in :func:`check_usable` and :func:`check_lit`, so that the same problem gets the same message.
"""

from __future__ import annotations

import functools
import warnings
from typing import NamedTuple

import jax
import numpy as np

from ..errors import InputError, InputWarning
from ..geometry import (
    Incidence,
    LightArrays,
    PixelGeometry,
    incidence_at,
    light_arrays,
    pixel_geometry,
    subpixel_geometry,
    surface_geometry,
)
from ..imageio import Image
from ..normals import NormalMap
from ..scene import Scene

__all__ = ["MIN_PIXELS", "NOTHING_LIT", "PLATEAU_MIN", "Samples", "SceneSamples", "any_channel", "boolean_mask",
           "check_finite", "check_lit", "check_usable", "clipped_plateau", "coarse", "image_samples", "rgb_pixels",
           "scene_samples"]

#: The fewest usable sphere pixels a fit accepts.
MIN_PIXELS = 10

#: The error for an image that no light reaches.
NOTHING_LIT = ("the scene's lights reach no visible pixel of the sphere (each is behind it or has zero "
               "power): nothing to fit; put a light on the camera's side")


class SceneSamples(NamedTuple):
    """What the scene alone decides: the sphere's pixels, the lights and the incidence at each
    sphere pixel (the same for every image of the scene; a mask only changes weights). With
    supersampling, ``incidence`` holds ``S`` rays per pixel, pixel after pixel (``(N * S, L)``;
    a ray that misses the sphere has zero radiance); the sphere's pixels are those whose centre
    is on it."""

    geometry: PixelGeometry
    lights: LightArrays
    incidence: Incidence


class Samples(NamedTuple):
    """The samples of one fit: ``target`` ``(N, 3)`` linear radiance, ``weight`` ``(N, 3)`` 0/1
    per channel (a clipped channel 0, the pixel's others 1), ``incidence`` of ``(N, L)``, and
    ``n_clipped``: the pixels (in the mask) with at least one channel clipped."""

    target: np.ndarray
    weight: np.ndarray
    incidence: Incidence
    n_clipped: int


def scene_samples(scene: Scene, dtype: str = "float32", supersample: int = 1, normals=None,
                  depth=None) -> SceneSamples:
    """The :class:`SceneSamples` of ``scene``, in ``dtype`` (the geometry itself computed in
    float64, not float32 values widened), with ``supersample x supersample`` rays per pixel
    (:func:`~pbrfit.geometry.subpixel_geometry`; 1: the pixel centre). With ``normals`` (a
    :class:`~pbrfit.normals.NormalMap` or an ``(H, W, 3)`` array) the surface is theirs
    (:func:`~pbrfit.geometry.surface_geometry`, at world z ``depth``), not the sphere."""
    check_scene(scene)
    if normals is None and scene.camera.width * scene.camera.height * supersample ** 2 <= CACHED_RAYS:
        try:
            return _sphere_samples(scene, dtype, supersample)
        except TypeError:           # a scene holding arrays (a pytree's leaves) is not hashable: no cache
            pass
    return _scene_samples(scene, dtype, supersample, normals, depth)


#: Scenes of at most this many rays keep their :class:`SceneSamples` (the last
#: :data:`CACHED_SCENES` of them): a second fit of the same scene skips its geometry (10 ms of a
#: 50 ms fit at 256x256).
CACHED_RAYS, CACHED_SCENES = 1 << 20, 4


@functools.lru_cache(maxsize=CACHED_SCENES)
def _sphere_samples(scene: Scene, dtype: str, supersample: int) -> SceneSamples:
    out = _scene_samples(scene, dtype, supersample, None, None)
    for x in jax.tree_util.tree_leaves(out):
        if isinstance(x, np.ndarray):
            x.flags.writeable = False       # shared between fits: nobody may change them
    return out


def _scene_samples(scene: Scene, dtype, supersample, normals, depth) -> SceneSamples:
    if normals is not None:
        if supersample != 1:
            raise InputError(f"supersample={supersample} with a normal map: a normal map gives one normal per "
                             "pixel, not its sub-pixel rays; drop --supersample")
        normals = normals if isinstance(normals, NormalMap) else NormalMap.from_array(normals)
        geom = surface_geometry(scene, normals, depth, dtype)
    else:
        geom = pixel_geometry(scene, dtype)
    idx = np.flatnonzero(geom.mask)
    lights = light_arrays(scene)
    lights = lights._replace(**{k: np.asarray(v, dtype) for k, v in lights._asdict().items() if v is not None})
    if supersample == 1:
        return SceneSamples(geom, lights, incidence_at(geom, idx, lights))
    return SceneSamples(geom, lights, incidence_at(subpixel_geometry(scene, supersample, dtype), idx, lights))


def image_samples(image, scene: Scene, mask=None, dtype: str = "float32",
                  seen: SceneSamples | None = None) -> Samples:
    """The :class:`Samples` of one image of ``scene`` (an :class:`~pbrfit.imageio.Image`, whose
    clipped pixels are left out, or an array of linear radiance), after checking it; ``seen``
    is the scene's :func:`scene_samples` when already computed."""
    check_scene(scene)
    geom, lights, inc = scene_samples(scene, dtype) if seen is None else seen
    target, weight, n_clipped = _pixels_to_fit(image, scene, mask, geom)
    check_lit(inc, weight, lights.power)
    return Samples(target, weight, inc, n_clipped)


def check_scene(scene, who: str = "fit()") -> None:
    """Refuse anything but a :class:`~pbrfit.scene.Scene`, naming how to make one."""
    if not isinstance(scene, Scene):
        raise InputError(f"{who} needs the Scene the image was taken with (default_scene(), load_scene(path) or "
                         f"Scene.from_dict(data)), got {type(scene).__name__}")


def check_pixels(image) -> None:
    """Refuse a path, or an array of anything but real floats, where linear radiance is expected,
    naming its dtype and the conversion."""
    if isinstance(image, (str, bytes)) or hasattr(image, "__fspath__"):
        raise InputError(f"fit() takes pixels, not the path {image!r}; pass read_image(path)")
    try:
        dtype = np.asarray(image).dtype
    except (TypeError, ValueError):     # rows of different lengths, or no array at all
        raise InputError(f"fit() takes an array of linear radiance, got a {type(image).__name__} that is not one "
                         "array (rows of different lengths?); pass a (height, width, 3) float array") from None
    if dtype.kind in "iub":
        raise InputError(f"fit() got an integer array ({dtype}): pass linear radiance as floats, "
                         "or read the file with read_image, which decodes its codes")
    if dtype.kind == "c":
        raise InputError(f"fit() takes real linear radiance, got a complex array ({dtype}); pass the radiance as "
                         "real floats (image.real.astype(np.float32) if the imaginary part is 0)")
    if dtype.kind != "f":
        raise InputError(f"fit() takes linear radiance as float16, float32 or float64, got {dtype} "
                         f"values ({type(image).__name__}); convert it with image.astype(np.float32)")


def rgb_pixels(image) -> np.ndarray:
    """An array of linear radiance as a fit takes it, float32, as files' channels are read:
    ``(H, W)``, ``(H, W, 1)`` and ``(H, W, 2)`` (grey + alpha) grey broadcast to RGB, ``(H, W, 4)``
    RGBA with alpha ignored; other shapes are returned as they are (for the caller to refuse)."""
    pixels = np.asarray(image, dtype=np.float32)
    if pixels.ndim == 3 and pixels.shape[-1] in (1, 2, 4):
        pixels = pixels[..., :3] if pixels.shape[-1] == 4 else pixels[..., 0]
    return np.repeat(pixels[..., None], 3, axis=-1) if pixels.ndim == 2 else pixels


def boolean_mask(mask) -> np.ndarray:
    """``mask`` as a boolean array: booleans, or numbers that are all 0 or 1; a weight map (0.5)
    is refused, not cast (every non-zero weight became True)."""
    arr = np.asarray(mask)
    if arr.dtype != bool:
        try:
            values = arr.astype(float)
        except (TypeError, ValueError):
            raise InputError(f"a mask is a boolean array (True: fit the pixel), got {arr.dtype}") from None
        if not np.all((values == 0) | (values == 1)):
            bad = values[(values != 0) & (values != 1)].ravel()[0]
            raise InputError(f"a mask is boolean (True: fit the pixel), got {arr.dtype} values such as {bad:g}; "
                             "pass mask > 0.5 (pbrfit has no per-pixel weights)")
    return arr.astype(bool, copy=False)


def warn_negative(values, keep, name: str) -> None:
    """Warn when usable pixels are negative beyond noise (below -5% of the brightest): linear
    radiance is never negative, so a black level was likely subtracted twice or the file holds
    something else; they are fitted as they are."""
    if values.size and values.min() >= 0:     # the usual case, without copying the pixels
        return
    v = np.asarray(values, np.float64)[np.asarray(keep, bool)]
    if not v.size or v.max() <= 0:
        return              # nothing lit at all: check_usable refuses it, saying why
    floor = -0.05 * v.max()
    if v.min() < floor:
        n = int((v.min(-1) < floor).sum())
        warnings.warn(f"{name} has {n} sphere pixels below -5% of its brightest (down to {v.min():.3g}): linear "
                      "radiance is never negative; check the black level (subtracted twice?) or the file",
                      InputWarning, stacklevel=2)


def check_usable(target, weight, name: str = "the image") -> None:
    """Refuse samples with fewer than :data:`MIN_PIXELS` usable pixels (a pixel is usable with
    any channel of ``weight`` ``(N, 3)`` above 0), or black on all of them."""
    used = weight > 0
    n_used = int(np.count_nonzero(any_channel(used)))
    if n_used < MIN_PIXELS:
        raise InputError(f"only {n_used} sphere pixels are usable (clipped or masked out); "
                         "use a darker exposure or a larger mask")
    if not np.any((target > 0) & used):
        if np.min(target[used]) < 0:         # a black level subtracted twice, an image negated
            raise InputError(f"{name} is negative or zero on every usable sphere pixel: linear radiance is never "
                             "negative; check the black level and the image's sign")
        raise InputError(f"{name} is black on every usable sphere pixel: nothing to fit; check the exposure "
                         "and the lights")


def any_channel(x):
    """Where any channel of a bool ``(N, 3)`` is set, column by column (NumPy's ``any(-1)`` over
    the minor axis of 3 took 0.4-0.9 ms of a 256x256 fit's samples, this 0.02)."""
    return x[:, 0] | x[:, 1] | x[:, 2]


def check_finite(values, keep, name: str = "the image") -> None:
    """Refuse NaN or Inf values ``(N, 3)`` where ``keep`` says they would be fitted (the
    background and masked-out pixels may hold anything)."""
    if np.isfinite(values).all():
        return
    bad = ~np.isfinite(values).all(-1) & keep
    if bad.any():
        raise InputError(f"{name} has {int(bad.sum())} NaN or Inf pixels; repair the image (or mask "
                         "them out) before fitting")


def check_lit(inc: Incidence, weight, power, message: str = NOTHING_LIT) -> None:
    """Refuse a fit where no light of ``power`` ``(L, 3)`` reaches any usable sample (every
    parameter would be free; ``weight`` ``(N,)`` or per channel ``(N, 3)``)."""
    powered = np.asarray(power).max(-1) > 0
    lit = (np.asarray(inc.n_dot_l)[:, powered] > 0).any(-1)         # (N,), or (N * S,)
    lit = lit.reshape(len(weight), -1).any(1)                        # a pixel is lit by any ray
    used = np.asarray(weight) > 0
    if not np.any(lit & (used if used.ndim == 1 else any_channel(used))):
        raise InputError(message)


#: The fewest pixels at a channel's maximum that make a clipped plateau (:func:`clipped_plateau`):
#: more than a render's ties (the sphere's pixels have the grid's eight-fold symmetry, so a render
#: under symmetric lights has its maximum at 8 pixels, each at exactly the same value).
PLATEAU_MIN = 20


def clipped_plateau(values, keep) -> np.ndarray:
    """Which channels ``(N, 3)`` bool of an array of linear radiance ``(N, 3)`` look clipped: a
    channel of the ``keep`` samples whose value is exactly that channel's maximum, where at least :data:`PLATEAU_MIN`
    of them share it and more than twice as many as share the next value below (clipping piles
    every brighter value onto one; a render has at most its symmetry's ties there, a noisy
    photograph none, and an image quantised to codes fewer at its top code than at the one
    below)."""
    out = np.zeros(values.shape, bool)
    every = keep.all()
    for c in range(values.shape[1]):
        # channel by channel (NumPy's reductions over the first axis of (N, 3) took 20x longer):
        # two passes over a channel without a plateau, 0.15 ms of a 256x256 fit's three
        col = values[:, c] if every else values[keep, c]
        top = col.max() if col.size else 0.0
        if not top > 0 or np.count_nonzero(col == top) < PLATEAU_MIN:
            continue
        below = col[col < top]
        n_next = int(np.count_nonzero(below == below.max())) if below.size else 0
        at = keep & (values[:, c] == top)
        if at.sum() > 2 * n_next:
            out[:, c] = at
    return out


def coarse(n: int, target: int = 4096) -> np.ndarray:
    """Every k-th of ``n`` samples, about ``target`` of them: where the profile start looks."""
    return np.arange(0, n, max(1, n // target))


def _pixels_to_fit(image, scene: Scene, mask, geom):
    """Linear targets ``(N, 3)``, 0/1 weights per channel ``(N, 3)`` (a clipped channel left
    out) and the count of pixels with a clipped channel, at the sphere pixels ``geom``, after
    checking the image."""
    clipped = covered = None
    if isinstance(image, Image):
        pixels, clipped, covered, name = image.pixels, image.clipped_channels, image.covered, image.path
    else:
        check_pixels(image)
        pixels, name = rgb_pixels(image), "the image"
    if pixels.ndim == 2:
        pixels = np.repeat(pixels[..., None], 3, axis=-1)
    if pixels.ndim != 3 or pixels.shape[-1] != 3:
        raise InputError(f"{name} has shape {pixels.shape}; pass (height, width, 3) RGB, (height, width) or "
                         "(height, width, 1) grey, (height, width, 2) grey + alpha or (height, width, 4) RGBA "
                         "(alpha is ignored)")
    h, w = scene.shape
    if pixels.shape[:2] != (h, w):
        raise InputError(f"{name} is {pixels.shape[1]}x{pixels.shape[0]} pixels but the scene's camera is "
                         f"{w}x{h}; pass a scene whose camera matches the image")
    # only the sphere's pixels are looked at (no full-image copies)
    idx = np.flatnonzero(geom.mask)
    keep = np.ones(len(idx), bool)
    if mask is not None:
        mask = boolean_mask(mask)
        if mask.shape != (h, w):
            raise InputError(f"mask has shape {mask.shape} but the image is {h}x{w}; pass a mask of the image's size")
        keep = mask.ravel()[idx]
    if covered is not None:         # pixels outside a file's data window: not in the file, left out
        keep = keep & covered.ravel()[idx]
    values = np.take(pixels.reshape(-1, 3), idx, axis=0)    # (5x faster than indexing by idx)
    check_finite(values, keep, name)
    warn_negative(values, keep, name)
    target = values.astype(np.float32, copy=False) if keep.all() else np.where(keep[:, None], values, 0.0).astype(
        np.float32)
    n_sphere = len(idx)
    if 0 < n_sphere < MIN_PIXELS:
        raise InputError(f"the sphere covers only {n_sphere} pixel{'s' * (n_sphere != 1)} of the {w}x{h} image, "
                         f"fewer than the {MIN_PIXELS} a fit needs; use a larger image")
    n_clipped = 0
    if clipped is None:         # an array: clipped where a channel piles up at its maximum
        on_sphere = clipped_plateau(values, keep)
        if on_sphere.any():
            warnings.warn(f"{name} has {int(any_channel(on_sphere).sum())} sphere pixels at exactly its maximum in a "
                          "channel, as a clipped image has: those channels left out as clipped (pass read_image's "
                          "Image, whose clipped channels are known, to decide yourself)", InputWarning, stacklevel=3)
    else:
        on_sphere = np.take(clipped.reshape(-1, 3), idx, axis=0)
    n_clipped = int(np.count_nonzero(keep & any_channel(on_sphere)))
    if n_sphere == 0:
        raise InputError("the sphere covers no pixel of the image; check the scene's sphere and camera")
    weight = (keep[:, None] & ~on_sphere).astype(np.float32)
    check_usable(target, weight, name)
    return target, weight, n_clipped
