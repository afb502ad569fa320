"""Light directions from photographs of a mirror (chrome) sphere.

In each image the highlight is the brightest blob on the sphere: the pixels within 90% of the
brightest value inside the mask that touch the brightest one. At its centroid the sphere's
normal ``n`` follows from the orthographic sphere model (the sphere fitted to the mask's
boundary), and the light lies along the mirror direction of the view ``v = (0, 0, 1)``:
``l = 2 (n . v) n - v`` (camera coordinates: x right, y up, z towards the camera).

Folders read by :func:`calibrate_lights`:

* the DiLiGenT layout without light files: ``filenames.txt`` and ``mask.png``;
* the CSE 455 layout: ``NAME.0.EXT``, ``NAME.1.EXT``, ... and ``NAME.mask.EXT`` in one folder.
"""

from __future__ import annotations

import os

import numpy as np

from .errors import InputError
from .files import read_lines, write_text
from .imageio import read_image, read_mask
from .photos.layouts import numbered_images
from .photos.sphere import fit_circle

__all__ = ["calibrate_lights", "highlight_direction", "write_directions"]


def _listing(folder: str) -> tuple[list[str], str]:
    """Image paths and the mask path of a chrome folder in either layout."""
    names = os.path.join(folder, "filenames.txt")
    if os.path.exists(names):
        images = [os.path.join(folder, name) for name in read_lines(names, "image list")]
        mask = os.path.join(folder, "mask.png")
    else:
        listing = numbered_images(folder)
        if listing is None:
            raise InputError(f"{folder} has neither filenames.txt nor a NAME.mask.EXT file; add "
                             "filenames.txt and mask.png (DiLiGenT layout)")
        images, mask = listing
    if not images:
        raise InputError(f"{folder} lists no chrome image; add the images")
    for path in images:
        if not os.path.exists(path):
            raise InputError(f"chrome image {path} is missing; add it or remove it from filenames.txt")
    if not os.path.exists(mask):
        raise InputError(f"{folder} has no mask ({os.path.basename(mask)}); add a mask of the chrome sphere")
    return images, mask


def highlight_direction(pixels: np.ndarray, mask: np.ndarray, circle, *, name: str = "image") -> np.ndarray:
    """The light direction of one chrome image (see the module docstring)."""
    from scipy import ndimage

    cx, cy, r = circle
    value = np.where(mask, pixels.mean(-1), 0.0)
    peak = float(value.max())
    lit = value[mask]
    if peak <= 0 or peak < 4 * float(np.median(lit)) or peak < 0.2:
        raise InputError(f"no highlight in chrome image {name} (brightest sphere pixel {peak:.3f}, median "
                         f"{float(np.median(lit)):.3f}); check that it shows a mirror sphere lit by one light")
    labels, _ = ndimage.label(value >= 0.9 * peak)
    blob = labels == labels[np.unravel_index(np.argmax(value), value.shape)]
    if blob.sum() > 0.05 * mask.sum():
        raise InputError(f"no highlight in chrome image {name}: its brightest region covers "
                         f"{100 * blob.sum() / mask.sum():.0f}% of the sphere; is it a mirror sphere?")
    ys, xs = np.nonzero(blob)
    w = value[ys, xs]
    x, y = np.sum((xs + 0.5) * w) / w.sum(), np.sum((ys + 0.5) * w) / w.sum()
    nx, ny = (x - cx) / r, -(y - cy) / r
    nz = np.sqrt(max(1.0 - nx * nx - ny * ny, 0.0))
    n = np.array([nx, ny, nz]) / np.linalg.norm([nx, ny, nz])
    light = 2.0 * n[2] * n - np.array([0.0, 0.0, 1.0])
    return light / np.linalg.norm(light)


def calibrate_lights(folder: str | os.PathLike, *, encoding: str | None = None) -> tuple[np.ndarray, list[str]]:
    """Light directions ``(N, 3)`` from a folder of chrome-sphere images, and their paths.
    Integer images are read as linear unless ``encoding="srgb"`` (as ``pbrfit fit DIR`` reads
    DiLiGenT folders)."""
    folder = os.fspath(folder)
    if not os.path.isdir(folder):
        raise InputError(f"{folder} is not a folder; pass the folder of chrome images")
    images, mask_path = _listing(folder)
    encoding = encoding or "linear"
    first = read_image(images[0], encoding=encoding)
    mask = read_mask(mask_path, first.shape)
    circle = fit_circle(mask)
    directions = []
    for path in images:
        img = first if path == images[0] else read_image(path, encoding=encoding)
        if img.shape != first.shape:
            raise InputError(f"chrome image {path} is {img.shape[1]}x{img.shape[0]}, the others "
                             f"{first.shape[1]}x{first.shape[0]}; all must be the same size")
        directions.append(highlight_direction(img.pixels, mask, circle, name=os.path.basename(path)))
    return np.asarray(directions), images


def write_directions(path: str, directions: np.ndarray, *, force: bool = False) -> None:
    """One ``x y z`` per line (DiLiGenT's light_directions.txt), written atomically."""
    write_text(path, "".join(f"{x:.6f} {y:.6f} {z:.6f}\n" for x, y, z in np.asarray(directions)), force=force)
