"""Light directions from photographs of a mirror (chrome) sphere.

In each image the highlight is the bright blob on the sphere: the pixels above
:data:`CORE` of the brightest value inside the mask that touch the brightest one (a chrome
ball is shot overexposed, so its highlight is a saturated core and a glow around it). The
blob stands for a cap of normals around the mirror normal ``h``: its pixels' normals (from
the orthographic sphere model, the sphere fitted to the mask's boundary) are averaged, each
weighted by the area of sphere it covers (``1 / n_z``: a pixel near the rim sees more of
the sphere) and by how far its value is above the threshold (a pixel the blob's edge crosses
counts in part: the sub-pixel edge), and the light lies along the mirror direction of the
view ``v = (0, 0, 1)``: ``l = 2 (h . v) h - v`` (camera coordinates: x right, y up, z
towards the camera). The centroid of the brightest pixels alone in the image (the method
before) was 0.3-0.5 degree off on simulated 8-bit chrome balls (median), this 0.1-0.17
(:func:`pbrfit.synthetic.simulate_chrome`, roughness 0.05-0.15).

Under perspective (the camera's intrinsics given: ``focal_px``, ``principal_px``) the sphere
is the cone of the mask's silhouette (:func:`~pbrfit.photos.sphere.fit_cone`: its centre's
direction and radius over distance), each blob pixel's normal is where its ray meets the
sphere, its area weight ``1 / (n . v)``, and the light is the mirror of the view at the mean
normal's surface point (``v`` from there to the camera): the orthographic formula with the view
each pixel really has. A sphere 4 radii away, read as orthographic, is off by degrees (the
view turns by up to 15 degrees across it): measured in tests.

Each light's uncertainty is how far the direction moves when the threshold does (from
:data:`CORE` to :data:`CORE_HIGH`): a blob that is not a symmetric cap (a rough ball, a
highlight cut by the rim) moves most. ``calibrate-lights`` writes it as a comment line.

Folders read by :func:`calibrate_lights`:

* the DiLiGenT layout without light files: ``filenames.txt`` and ``mask.png``;
* the CSE 455 layout: ``NAME.0.EXT``, ``NAME.1.EXT``, ... and ``NAME.mask.EXT`` in one folder.
"""

from __future__ import annotations

import os
from typing import NamedTuple

import numpy as np

from .errors import InputError
from .files import read_lines, write_text
from .imageio import read_image, read_mask
from .photos.layouts import numbered_images
from .photos.sphere import fit_circle, fit_cone, pixel_rays

__all__ = ["CORE", "CORE_HIGH", "Pinhole", "calibrate_lights", "highlight_direction", "write_directions"]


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


#: The blob's threshold, as a fraction of the brightest sphere pixel (linear values), and the
#: higher one whose answer gives each light's uncertainty.
CORE, CORE_HIGH = 0.25, 0.5


class Pinhole(NamedTuple):
    """A calibrated pinhole (pixels x right, y down) and the sphere it sees: its ``centre`` in
    camera coordinates, in units of its radius."""

    focal_px: float
    principal_px: tuple[float, float]
    centre: np.ndarray

    @classmethod
    def from_mask(cls, mask: np.ndarray, focal_px: float, principal_px) -> Pinhole:
        direction, ratio = fit_cone(mask, focal_px, principal_px)
        return cls(float(focal_px), (float(principal_px[0]), float(principal_px[1])), direction / ratio)

    def surface(self, x, y):
        """The unit normals ``(N, 3)`` where the rays through pixel positions ``x``, ``y`` first
        meet the sphere (a ray that misses takes its closest approach: the rim), and the unit
        views ``(N, 3)`` back along the rays."""
        rays = pixel_rays(x, y, self.focal_px, self.principal_px)
        along = rays @ self.centre
        t = along - np.sqrt(np.maximum(along * along - (self.centre @ self.centre - 1.0), 0.0))
        normal = t[:, None] * rays - self.centre
        return normal / np.linalg.norm(normal, axis=1, keepdims=True), -rays


def highlight_direction(pixels: np.ndarray, mask: np.ndarray, circle, *, name: str = "image",
                        core: float = CORE, pinhole: Pinhole | None = None) -> np.ndarray:
    """The light direction of one chrome image (see the module docstring): the sphere is
    ``circle`` (orthographic) or, when given, the ``pinhole``'s."""
    from scipy import ndimage

    cx, cy, r = circle
    value = np.where(mask, pixels.mean(-1), 0.0)
    peak = float(value.max())
    lit = value[mask]
    if peak <= 0 or peak < 4 * float(np.median(lit)) or peak < 0.2:
        raise InputError(f"no highlight in chrome image {name} (brightest sphere pixel {peak:.3f}, median "
                         f"{float(np.median(lit)):.3f}); check that it shows a mirror sphere lit by one light")
    labels, _ = ndimage.label(value >= core * peak)
    blob = labels == labels[np.unravel_index(np.argmax(value), value.shape)]
    if blob.sum() > 0.05 * mask.sum():
        raise InputError(f"no highlight in chrome image {name}: its brightest region covers "
                         f"{100 * blob.sum() / mask.sum():.0f}% of the sphere; is it a mirror sphere?")
    ys, xs = np.nonzero(blob)
    if pinhole is None:
        nx, ny = (xs + 0.5 - cx) / r, -(ys + 0.5 - cy) / r
        normals = np.stack([nx, ny, np.sqrt(np.clip(1.0 - nx * nx - ny * ny, 1e-6, None))], 1)
        cos_view = normals[:, 2]
    else:
        normals, views = pinhole.surface(xs + 0.5, ys + 0.5)
        cos_view = np.clip(np.sum(normals * views, 1), 1e-3, None)
    w = np.clip((value[ys, xs] - core * peak) / ((1.0 - core) * peak), 1e-3, 1.0) / cos_view
    n = w @ normals
    n /= np.linalg.norm(n)
    view = np.array([0.0, 0.0, 1.0])
    if pinhole is not None:
        view = -(pinhole.centre + n) / np.linalg.norm(pinhole.centre + n)
    light = 2.0 * (n @ view) * n - view
    return light / np.linalg.norm(light)


def _angle(a, b) -> float:
    return float(np.degrees(np.arccos(np.clip(np.dot(a, b), -1.0, 1.0))))


def calibrate_lights(folder: str | os.PathLike, *, encoding: str | None = None, uncertainty: bool = False,
                     focal_px: float | None = None, principal_px=None):
    """Light directions ``(N, 3)`` from a folder of chrome-sphere images, and their paths (and
    with ``uncertainty``, each light's in degrees, ``(N,)``, third). Integer images are read as
    linear unless ``encoding="srgb"`` or the file records sRGB (a PNG's cICP chunk; as
    ``pbrfit fit DIR`` reads DiLiGenT folders). With
    ``focal_px`` (pixels) the camera is that pinhole, its principal point ``principal_px``
    (pixels x right, y down; default the image centre); otherwise orthographic."""
    folder = os.fspath(folder)
    if not os.path.isdir(folder):
        raise InputError(f"{folder} is not a folder; pass the folder of chrome images")
    images, mask_path = _listing(folder)
    first = read_image(images[0], encoding=encoding, default="linear")
    mask = read_mask(mask_path, first.shape)
    circle = fit_circle(mask)
    pinhole = None
    if focal_px is not None:
        if not (np.isfinite(focal_px) and focal_px > 0):
            raise InputError(f"the focal length must be a positive number of pixels, got {focal_px:g}")
        h, w = first.shape[:2]
        principal_px = (w / 2, h / 2) if principal_px is None else tuple(principal_px)
        if len(principal_px) != 2 or not np.all(np.isfinite(principal_px)):
            raise InputError(f"the principal point is two finite pixel coordinates x,y; got {principal_px}")
        pinhole = Pinhole.from_mask(mask, focal_px, principal_px)
    directions, spread = [], []
    for path in images:
        img = first if path == images[0] else read_image(path, encoding=encoding, default="linear")
        if img.shape != first.shape:
            raise InputError(f"chrome image {path} is {img.shape[1]}x{img.shape[0]}, the others "
                             f"{first.shape[1]}x{first.shape[0]}; all must be the same size")
        directions.append(highlight_direction(img.pixels, mask, circle, name=os.path.basename(path),
                                              pinhole=pinhole))
        if uncertainty:
            high = highlight_direction(img.pixels, mask, circle, name=os.path.basename(path), core=CORE_HIGH,
                                       pinhole=pinhole)
            spread.append(_angle(directions[-1], high))
    if uncertainty:
        return np.asarray(directions), images, np.asarray(spread)
    return np.asarray(directions), images


def write_directions(path: str, directions: np.ndarray, *, force: bool = False, uncertainty=None,
                     names=None) -> None:
    """One ``x y z`` per line (DiLiGenT's light_directions.txt), written atomically; with
    ``uncertainty`` (degrees per light) a comment line ``# NAME: +- U deg`` before each."""
    lines = []
    for i, (x, y, z) in enumerate(np.asarray(directions)):
        if uncertainty is not None:
            name = os.path.basename(names[i]) if names is not None else f"light {i}"
            lines.append(f"# {name}: +- {uncertainty[i]:.2f} deg (the direction's move when the blob's threshold "
                         f"goes from {CORE:g} to {CORE_HIGH:g} of the peak)\n" if i == 0 else
                         f"# {name}: +- {uncertainty[i]:.2f} deg\n")
        lines.append(f"{x:.6f} {y:.6f} {z:.6f}\n")
    write_text(path, "".join(lines), force=force)
