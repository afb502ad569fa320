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

A ball may show more than its light. Pixels above the threshold in at least half of the images
(and 3), counted where their image has another blob besides, are a fixed reflection (a window,
a lamp): left out of every image, with a warning (lights close together, or one shot again,
light the same pixels in their images alone, and are no reflection).
An image with separate blobs (connected regions) takes the strongest (the largest sum of
values above the threshold: which blob holds the brightest pixel says nothing once several
are clipped at 1.0); a rival at least :data:`RIVAL` as strong is named in a warning and its
angle counted in the image's uncertainty.

Each light's uncertainty is how far the direction moves when the threshold does (from
:data:`CORE` to :data:`CORE_HIGH`; a blob that is not a symmetric cap, a rough ball or a
highlight cut by the rim, moves most), or the angle to a rival blob. It is the blob's own:
it does not count the mask, whose error is larger, stated beside it as how far the light
moves with the mask 1 px off (moved right, moved down, grown: their root sum of squares;
1.4 degree on the CSE 455 ball, whose lights.txt we match to a median 2.2, against +-
0.02-0.12 for the threshold), nor the camera model (a perspective ball read as orthographic:
degrees). ``calibrate-lights`` writes both as a comment line.

Folders read by :func:`calibrate_lights`:

* the DiLiGenT layout without light files: ``filenames.txt`` and ``mask.png``;
* the CSE 455 layout: ``NAME.0.EXT``, ``NAME.1.EXT``, ... and ``NAME.mask.EXT`` in one folder.
"""

from __future__ import annotations

import os
import warnings
from typing import NamedTuple

import numpy as np

from .errors import InputError, InputWarning
from .files import read_lines, write_text
from .imageio import read_image, read_mask
from .photos.layouts import numbered_images
from .photos.sphere import fit_circle, fit_cone, pixel_rays

__all__ = ["CORE", "CORE_HIGH", "RIVAL", "Blobs", "Pinhole", "calibrate_lights", "highlight_direction",
           "highlight_directions", "write_directions"]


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


class Blobs(NamedTuple):
    """The bright blobs of a chrome image, strongest first: each one's mirror direction
    ``(K, 3)``, ``strength`` over the strongest's ``(K,)`` (its sum of values above the
    threshold) and centre ``(K, 2)`` (pixels x, y)."""

    directions: np.ndarray
    strength: np.ndarray
    centre_px: np.ndarray


def highlight_direction(pixels: np.ndarray, mask: np.ndarray, circle, *, name: str = "image",
                        core: float = CORE, pinhole: Pinhole | None = None) -> np.ndarray:
    """The light direction of one chrome image (see the module docstring): the sphere is
    ``circle`` (orthographic) or, when given, the ``pinhole``'s; the strongest blob's
    (:func:`highlight_directions`)."""
    return highlight_directions(pixels, mask, circle, name=name, core=core, pinhole=pinhole).directions[0]


def highlight_directions(pixels: np.ndarray, mask: np.ndarray, circle, *, name: str = "image",
                         core: float = CORE, pinhole: Pinhole | None = None, exclude=None) -> Blobs:
    """The :class:`Blobs` of one chrome image: its separate bright regions (connected, above
    ``core`` of the peak), strongest first. One light makes one blob; another (a second light,
    a window, a lamp's reflection) is judged by :func:`calibrate_lights`. Which blob holds the
    brightest pixel says nothing: with a clipped highlight several pixels are at 1.0, and the
    first in raster order was taken (a reflection's, 46-112 degrees from the light).
    ``exclude`` ``(H, W)`` bool: pixels left out (:func:`calibrate_lights`' fixed reflections)."""
    from scipy import ndimage

    value = np.where(mask if exclude is None else mask & ~exclude, pixels.mean(-1), 0.0)
    peak = float(value.max())
    lit = value[mask]
    if peak <= 0 or peak < 4 * float(np.median(lit)) or peak < 0.2:
        raise InputError(f"no highlight in chrome image {name} (brightest sphere pixel {peak:.3f}, median "
                         f"{float(np.median(lit)):.3f}); check that it shows a mirror sphere lit by one light")
    labels, count = ndimage.label(value >= core * peak)
    strength = ndimage.sum(value - core * peak, labels, np.arange(1, count + 1))
    order = np.argsort(-strength, kind="stable")
    first = labels == order[0] + 1
    if first.sum() > 0.05 * mask.sum():
        raise InputError(f"no highlight in chrome image {name}: its brightest region covers "
                         f"{100 * first.sum() / mask.sum():.0f}% of the sphere; is it a mirror sphere?")
    lights = [_blob_light(labels == k + 1, value, circle, core * peak, peak, pinhole) for k in order]
    centres = np.asarray(ndimage.center_of_mass(value >= core * peak, labels, order + 1))[:, ::-1]
    return Blobs(np.asarray(lights), strength[order] / strength[order[0]], centres)


def _blob_light(blob, value, circle, threshold: float, peak: float, pinhole: Pinhole | None) -> np.ndarray:
    """The mirror direction of one blob's pixels (the module docstring's average of normals)."""
    cx, cy, r = circle
    ys, xs = np.nonzero(blob)
    if pinhole is None:
        nx, ny = (xs + 0.5 - cx) / r, -(ys + 0.5 - cy) / r
        normals = np.stack([nx, ny, np.sqrt(np.clip(1.0 - nx * nx - ny * ny, 1e-6, None))], 1)
        cos_view = normals[:, 2]
    else:
        normals, views = pinhole.surface(xs + 0.5, ys + 0.5)
        cos_view = np.clip(np.sum(normals * views, 1), 1e-3, None)
    w = np.clip((value[ys, xs] - threshold) / (peak - threshold), 1e-3, 1.0) / cos_view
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
    """Light directions ``(N, 3)`` from a folder of chrome-sphere images, and their paths; with
    ``uncertainty`` also, in degrees ``(N,)`` each, how far each light moves when the blob's
    threshold does (or, larger, the angle to a rival blob: :data:`RIVAL`), and how far it moves
    with the mask 1 px off (moved right, moved down, grown: their root sum of squares), which
    the first does not count. Integer images are read as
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
    pixels = []
    for path in images:
        img = first if path == images[0] else read_image(path, encoding=encoding, default="linear")
        if img.shape != first.shape:
            raise InputError(f"chrome image {path} is {img.shape[1]}x{img.shape[0]}, the others "
                             f"{first.shape[1]}x{first.shape[0]}; all must be the same size")
        pixels.append(img.pixels.mean(-1, keepdims=True, dtype=np.float32))
    names = [os.path.basename(p) for p in images]
    fixed = _fixed_reflections(pixels, mask, len(images))
    found, spread = [], []
    off = _masks_off(mask, pinhole) if uncertainty else []
    for name, grey in zip(names, pixels):
        found.append(highlight_directions(grey, mask, circle, name=name, pinhole=pinhole, exclude=fixed))
        if uncertainty:     # the blob at the higher threshold nearest this one's direction, and the mask's moves
            high = highlight_directions(grey, mask, circle, name=name, core=CORE_HIGH, pinhole=pinhole,
                                        exclude=fixed).directions
            d = found[-1].directions[0]
            moves = [_angle(d, highlight_directions(grey, mask, c, name=name, pinhole=p, exclude=fixed).directions[0])
                     for c, p in off]
            spread.append((min(_angle(d, h) for h in high), float(np.sqrt(np.sum(np.square(moves))))))
    ambiguity = _rivals(found, names)
    directions = np.asarray([b.directions[0] for b in found])
    if uncertainty:
        spread = np.asarray(spread).reshape(-1, 2)
        return directions, images, np.maximum(spread[:, 0], ambiguity), spread[:, 1]
    return directions, images


def _masks_off(mask, pinhole: Pinhole | None) -> list:
    """The sphere (``(circle, pinhole)``) of the mask 1 px off: moved right, moved down, grown."""
    from scipy import ndimage

    right, down = np.zeros_like(mask), np.zeros_like(mask)
    right[:, 1:], down[1:] = mask[:, :-1], mask[:-1]
    out = []
    for m in (right, down, ndimage.binary_dilation(mask)):
        p = None if pinhole is None else Pinhole.from_mask(m, pinhole.focal_px, pinhole.principal_px)
        out.append((fit_circle(m), p))
    return out


#: A second blob at least this strong (of the strongest: :func:`highlight_directions`) is a rival.
RIVAL = 0.25


def _fixed_reflections(pixels, mask, n: int) -> np.ndarray | None:
    """The sphere's pixels above :data:`CORE` of their image's peak in at least half of the
    images (and 3), each counted where its image has another blob besides: what no one light
    lights (a window, a lamp, a glint of the stand), left out of every image's blobs, with a
    warning. None where there are none. (Bright in half the images alone is no reflection:
    lights close together light overlapping highlights, and a light shot twice the same one;
    counted so, their own highlights were left out, 4-8 degrees off. A fixed reflection may be
    the strongest blob of its images: a clipped disc was, beside a ball's real highlights.)"""
    from scipy import ndimage

    if n < 3:
        return None
    apart = np.zeros(mask.shape, int)
    for g in pixels:
        value = np.where(mask, g[..., 0], 0.0)
        labels, count = ndimage.label(value >= CORE * value.max())
        if count >= 2:
            apart += labels > 0
    lit = apart
    fixed = lit >= max(3, n / 2)
    if not fixed.any():
        return None
    ys, xs = np.nonzero(fixed)
    warnings.warn(InputWarning(
        f"{int(fixed.sum())} sphere pixels around pixel {xs.mean():.0f}, {ys.mean():.0f} are bright in at least half "
        f"of the {n} chrome images (up to {int(lit.max())}): a fixed reflection (a window, a lamp), not a light; "
        "they are left out of every image's highlight: mask them out of the sphere to be sure"), stacklevel=3)
    return fixed


def _rivals(found: list[Blobs], names: list[str]) -> np.ndarray:
    """Each image's ambiguity (degrees: the angle from its strongest blob, taken as its light,
    to the farthest rival, :data:`RIVAL`; 0 where none), with a warning naming each image that
    has one."""
    ambiguity = np.zeros(len(found))
    for i, blobs in enumerate(found):
        rivals = np.flatnonzero(blobs.strength >= RIVAL)[1:]
        if not len(rivals):
            continue
        ambiguity[i] = max(_angle(blobs.directions[0], blobs.directions[k]) for k in rivals)
        k = rivals[0]
        x, y = blobs.centre_px[k]
        warnings.warn(InputWarning(
            f"chrome image {names[i]} has {len(rivals) + 1} bright blobs: the light is taken from the strongest, but "
            f"another (at pixel {x:.0f}, {y:.0f}) is {blobs.strength[k]:.2f} times as strong and "
            f"{_angle(blobs.directions[0], blobs.directions[k]):.1f} deg away (a second light or a reflection); its "
            "uncertainty counts that angle: mask the other out if it is not this image's light"), stacklevel=3)
    return ambiguity


def write_directions(path: str, directions: np.ndarray, *, force: bool = False, uncertainty=None,
                     names=None, mask_deg=None) -> None:
    """One ``x y z`` per line (DiLiGenT's light_directions.txt), written atomically; with
    ``uncertainty`` (degrees per light) a comment line ``# NAME: +- U deg`` before each, and
    with ``mask_deg`` (degrees per light) what a mask 1 px off would move it."""
    lines = []
    for i, (x, y, z) in enumerate(np.asarray(directions)):
        if uncertainty is not None:
            name = os.path.basename(names[i]) if names is not None else f"light {i}"
            line = f"# {name}: +- {uncertainty[i]:.2f} deg"
            if i == 0:
                line += (f" (the direction's move when the blob's threshold goes from {CORE:g} to {CORE_HIGH:g} of "
                         "the peak, or the angle to a rival blob; not the mask's error, nor the camera model's)")
            if mask_deg is not None:
                line += f"; {mask_deg[i]:.2f} deg if the mask is 1 px off"
            lines.append(line + "\n")
        lines.append(f"{x:.6f} {y:.6f} {z:.6f}\n")
    write_text(path, "".join(lines), force=force)
