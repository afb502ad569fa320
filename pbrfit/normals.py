"""Known normals: a normal map (and optionally a depth map) in place of the sphere.

A normal map holds, per pixel, the unit surface normal in **camera coordinates**: x right,
y up, z towards the camera (the scene's world axes for the orthographic camera, and
DiLiGenT's). It is read from

* a float EXR or TIFF of the unit vectors themselves;
* an 8- or 16-bit PNG or TIFF encoding ``n * 0.5 + 0.5`` per channel (as normal-map textures do),
  its codes read as they are whatever encoding the file records (a normal map is data; one
  whose codes are unit normals only decoded from sRGB is refused, saying so);
* DiLiGenT's ``Normal_gt.mat`` (the array ``Normal_gt``, height x width x 3).

A pixel's normal is valid where it is finite, of length within :data:`UNIT_TOL` of 1 before
it is normalised (zero vectors mark the background in DiLiGenT and in most renderers; a map
most of whose vectors are not unit, or that is all zero, is refused) and faces the camera
(``n_z > 0``); the fit uses only valid pixels (and the mask, when there is one).

The surface points themselves matter only for point lights. They lie under each pixel
centre of the orthographic camera (x, y as the sphere's pixels) at world ``z`` from a
**depth map** (a one-channel float EXR/TIFF of world z per pixel) or, without one, at
``z = 0``: the plane through the world origin facing the camera (:data:`DEFAULT_DEPTH`).
"""

from __future__ import annotations

import os
from typing import NamedTuple

import numpy as np

from .errors import InputError
from .files import missing
from .imageio import read_codes, read_data

__all__ = ["DEFAULT_DEPTH", "NORMAL_FILES", "UNIT_TOL", "NormalMap", "normal_geometry_arrays", "read_depth",
           "read_normals"]

#: How far from 1 the length of a stored normal may be (8-bit PNGs: about 0.01).
UNIT_TOL = 0.1

#: The world z of the surface under every pixel when no depth map is given.
DEFAULT_DEPTH = 0.0

#: A DiLiGenT folder's normal maps, picked up by themselves (in this order).
NORMAL_FILES = ("Normal_gt.mat", "normals.exr")


class NormalMap(NamedTuple):
    """Unit ``normal`` ``(H, W, 3)`` float64 (``(0, 0, 1)`` where not valid), ``valid``
    ``(H, W)`` bool, and the ``source`` it was read from."""

    normal: np.ndarray
    valid: np.ndarray
    source: str = "normals"

    @classmethod
    def from_array(cls, normals, source: str = "normals") -> NormalMap:
        """Check and normalise an ``(H, W, 3)`` array of camera-space normals (invalid pixels:
        zero, non-finite, or facing away from the camera)."""
        n = np.asarray(normals, np.float64)
        if n.ndim != 3 or n.shape[-1] != 3:
            raise InputError(f"{source} has shape {n.shape}; a normal map is (height, width, 3): x right, y up, "
                             "z towards the camera")
        finite = np.isfinite(n).all(-1)
        n = np.where(finite[..., None], n, 0.0)
        length = np.linalg.norm(n, axis=-1)
        valid = finite & (np.abs(length - 1.0) < UNIT_TOL)
        unit = n / np.where(valid, length, 1.0)[..., None]
        if not (finite & (length > 0)).any():
            nothing = "zero" if finite.all() else "zero or not finite"
            raise InputError(f"{source} holds no normals: every pixel is {nothing}; write the unit normals (x right, "
                             "y up, z towards the camera), zero only off the object")
        if valid.sum() < 0.5 * (finite & (length > 0)).sum():
            hint = (" (its values lie in [0, 1]: an encoded n * 0.5 + 0.5 map stored as float; store it as an "
                    "8/16-bit PNG or decode it)") if n.min() >= 0 and n.max() <= 1 else ""
            raise InputError(f"{source} holds mostly no unit normals{hint}; write unit vectors (x right, y up, "
                             "z towards the camera)")
        facing = valid & (unit[..., 2] > 0)
        if not facing.any():
            raise InputError(f"{source}: every normal faces away from the camera (z <= 0); normals here have z "
                             "towards the camera (flip z if your map points it into the image)")
        return cls(np.where(facing[..., None], unit, np.array([0.0, 0.0, 1.0])), facing, source)

    def check_shape(self, shape, what: str = "the images") -> None:
        if self.valid.shape != tuple(shape):
            h, w = self.valid.shape
            raise InputError(f"normal map {self.source} is {w}x{h} but {what} are {shape[1]}x{shape[0]}; "
                             "use a normal map of the images' size")


def read_normals(path: str | os.PathLike, shape=None) -> NormalMap:
    """A :class:`NormalMap` from a file (see the module docstring), checked against the
    images' ``(height, width)`` ``shape`` when given."""
    path = os.fspath(path)
    if not os.path.exists(path):
        raise missing(path, "normal map")
    if path.lower().endswith(".mat"):
        normals = _read_mat(path)
    else:
        img, recorded = read_codes(path)      # codes are data: n * 0.5 + 0.5, whatever the file records
        normals = img.pixels.astype(np.float64)
        if img.bits != 32:        # an integer file: n * 0.5 + 0.5 per channel
            normals = normals * 2.0 - 1.0
            normals[(img.pixels == 0).all(-1)] = 0.0      # black background: no normal
            if recorded == "srgb" and not _mostly_unit(normals) and _mostly_unit(_srgb_decoded(img.pixels)):
                raise InputError(f"{path} records that it is sRGB-encoded, and its codes are unit normals only "
                                 "decoded from sRGB; a normal map is data, not colour: write its n * 0.5 + 0.5 "
                                 "codes linear (no sRGB transfer)")
    out = NormalMap.from_array(normals, path)
    if shape is not None:
        out.check_shape(shape)
    return out


def _mostly_unit(n) -> bool:
    """Whether most nonzero vectors of ``n`` ``(H, W, 3)`` are unit (:data:`UNIT_TOL`), as
    :meth:`NormalMap.from_array` asks."""
    length = np.linalg.norm(n, axis=-1)
    return bool((np.abs(length - 1.0) < UNIT_TOL).sum() >= 0.5 * (length > 0).sum())


def _srgb_decoded(codes) -> np.ndarray:
    """The normals of a PNG's codes ``(H, W, 3)`` in [0, 1] decoded from sRGB first (0: black background)."""
    from .conventions import srgb_to_linear

    n = np.asarray(srgb_to_linear(np.asarray(codes, np.float64)), np.float64) * 2.0 - 1.0
    n[(np.asarray(codes) == 0).all(-1)] = 0.0
    return n


def _read_mat(path: str) -> np.ndarray:
    import scipy.io

    try:
        data = scipy.io.loadmat(path)
    except Exception as e:    # scipy raises ValueError, TypeError, MatReadError... on a damaged file
        raise InputError(f"cannot read {path} as a MATLAB file ({str(e).splitlines()[0] if str(e) else 'damaged'}); "
                         "pass DiLiGenT's Normal_gt.mat or a normal map EXR/PNG") from None
    arrays = {k: v for k, v in data.items() if not k.startswith("__") and getattr(v, "ndim", 0) == 3
              and v.shape[-1] == 3}
    if "Normal_gt" in arrays:
        return np.asarray(arrays["Normal_gt"], np.float64)
    if len(arrays) == 1:
        return np.asarray(next(iter(arrays.values())), np.float64)
    raise InputError(f"{path} holds no (height, width, 3) array named Normal_gt (found: "
                     f"{', '.join(sorted(arrays)) or 'none'}); save the normals as Normal_gt")


def read_depth(path: str | os.PathLike, shape) -> np.ndarray:
    """World z per pixel ``(H, W)`` float64 from a float EXR/TIFF (its first channel)."""
    path = os.fspath(path)
    if not os.path.exists(path):
        raise missing(path, "depth map")
    img = read_data(path, encoding="linear")
    if img.bits != 32:
        raise InputError(f"depth map {path} is a {img.bits}-bit integer image; depth is world z per pixel, "
                         "stored as a float EXR or TIFF")
    depth = img.pixels[..., 0].astype(np.float64)
    if img.pixels.ndim == 3 and not np.array_equal(img.pixels[..., 1:], np.repeat(img.pixels[..., :1], 2, -1),
                                                   equal_nan=True):
        raise InputError(f"depth map {path} has channels that differ (an image or a normal map?); depth is one "
                         "channel of world z per pixel")
    if depth.shape != tuple(shape):
        raise InputError(f"depth map {path} is {depth.shape[1]}x{depth.shape[0]} but the images are "
                         f"{shape[1]}x{shape[0]}; use a depth map of the images' size")
    return depth


def normal_geometry_arrays(scene, normals: NormalMap, depth=None):
    """``(normal, position, mask)`` of the pixels of ``scene``'s orthographic camera on the
    surface of a normal map (positions at the pixel centres, world z from ``depth`` or
    :data:`DEFAULT_DEPTH`), float64. A pinhole camera is refused: its surface points need
    the depth along each ray, which a normal map does not give."""
    cam = scene.camera
    if cam.projection == "perspective":
        raise InputError("normal maps are read for the orthographic camera only; drop the camera's "
                         "\"projection\": \"perspective\" (directional lights need no surface positions)")
    normals.check_shape(scene.shape, "the scene's camera's images")
    s = cam.pixel_size
    x = (np.arange(cam.width) + 0.5 - cam.width / 2) * s
    y = (cam.height / 2 - np.arange(cam.height) - 0.5) * s
    xx, yy = np.meshgrid(x, y)
    zz = np.full(xx.shape, DEFAULT_DEPTH) if depth is None else np.asarray(depth, np.float64)
    if zz.shape != xx.shape:
        raise InputError(f"depth has shape {zz.shape} but the camera is {cam.height}x{cam.width}; pass a depth "
                         "map of the images' size")
    valid = normals.valid & np.isfinite(zz)
    return normals.normal, np.stack([xx, yy, np.where(valid, zz, 0.0)], -1), valid
