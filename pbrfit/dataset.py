"""Photographs: datasets of one sphere under many lights, fitted jointly.

Two layouts are read by :func:`load_dataset` (and ``pbrfit fit DIR``):

* **DiLiGenT** (the photometric-stereo standard), a folder with ``filenames.txt`` (one image
  name per line), ``light_directions.txt`` (one unit vector per line, camera coordinates: x
  right, y up, z towards the camera), optionally ``light_intensities.txt`` (RGB per image; the
  pixels are divided by them) and ``mask.png``. Images are linear (16-bit PNG) unless told
  otherwise. Each light is directional with irradiance 1.
* **pbrfit's dataset JSON**::

      {"images": [{"file": "a.png", "lights": [LIGHT, ...]}, ...],
       "encoding": "srgb",
       "mask": "mask.png",
       "sphere": {"center_px": [256, 170], "radius_px": 150},
       "camera": {...}}

  with lights as in scene files. Paths are relative to the JSON file.

The sphere is placed, in this order of preference, from ``sphere.center_px``/``radius_px``
(pixels; x right, y down from the image's top-left corner), from a scene-style ``sphere`` and
``camera`` in world units, from a least-squares circle fit to the mask's boundary (robust to a
ragged mask), or from the images' lit region. With a sphere in pixels, world units are sphere
radii from the image centre (x right, y up), which is where point lights are given.

Pixels farther than ``edge`` (default 0.95) of the radius from the centre are left out: their
normals (more than 72 degrees from the view) are the least certain. A fit uses at most
``max_samples`` pixel samples over all images, taken on a regular grid.
"""

from __future__ import annotations

import dataclasses
import json
import math
import os
import time
from typing import Any

import numpy as np

from .errors import InputError
from .fit import FitResult, _coarse, _fit_samples, _predict, check_options, make_result
from .imageio import Image, read_image, read_mask
from .render import incidence_kept, light_arrays, pixel_geometry, shading_terms
from .scene import Light, Scene, _finite, _parse_scene, _show, load_json

__all__ = ["Dataset", "View", "fit_circle", "fit_dataset", "load_dataset", "read_directions",
           "sphere_scene"]


@dataclasses.dataclass(frozen=True)
class View:
    """One photograph of the dataset and the lights that lit it."""

    name: str
    image: Image
    lights: tuple[Light, ...]


@dataclasses.dataclass(frozen=True)
class Dataset:
    """Images of one sphere, one camera, one image per lighting. ``scene`` holds the camera
    and the sphere (its lights are unused: each view has its own); ``mask`` is True on pixels
    that may be fitted."""

    views: tuple[View, ...]
    scene: Scene
    mask: np.ndarray | None
    source: str


def read_lines(path: str, what: str) -> list[str]:
    """The non-empty lines of a small text file, or an :class:`InputError` saying why not."""
    try:
        with open(path, encoding="utf-8") as f:
            return [line.strip() for line in f if line.strip()]
    except FileNotFoundError:
        raise InputError(f"{what} {path} does not exist; add it") from None
    except (OSError, UnicodeDecodeError) as e:
        raise InputError(f"cannot read {what} {path} ({e}); pass a readable UTF-8 text file") from None


def read_directions(path: str) -> np.ndarray:
    """Unit light directions, one ``x y z`` per line (a first line holding only the count, as
    in the CSE 455 sets, is skipped). Raises :class:`InputError` naming the bad line."""
    lines = [l.split() for l in read_lines(path, "light file")]
    if lines and len(lines[0]) == 1:
        lines = lines[1:]
    rows = []
    for i, parts in enumerate(lines, 1):
        try:
            v = [float(x) for x in parts]
        except ValueError:
            v = []
        if len(v) != 3 or not all(map(math.isfinite, v)) or not any(v):
            raise InputError(f"{path}, line {i}: expected three numbers x y z of a non-zero direction, "
                             f"got {' '.join(parts)!r}")
        rows.append(v)
    d = np.asarray(rows, float).reshape(-1, 3)
    return d / np.linalg.norm(d, axis=1, keepdims=True)


def fit_circle(mask: np.ndarray) -> tuple[float, float, float]:
    """Centre ``(x, y)`` and radius of the disc in a boolean mask, in pixels (x right, y down,
    pixel centres at +0.5): a least-squares circle (Kasa) through the boundary pixels,
    refitted three times without the boundary points more than 3 robust deviations off it (a
    ragged or notched mask), plus half a pixel (boundary pixel centres lie inside the edge)."""
    inner = mask.copy()
    inner[1:-1, 1:-1] &= mask[:-2, 1:-1] & mask[2:, 1:-1] & mask[1:-1, :-2] & mask[1:-1, 2:]
    inner[[0, -1], :] = False
    inner[:, [0, -1]] = False
    ys, xs = np.nonzero(mask & ~inner)
    if len(xs) < 8:
        raise InputError("the mask's sphere is too small to fit a circle to (fewer than 8 edge pixels)")
    x, y = xs + 0.5, ys + 0.5
    keep = np.ones(len(x), bool)
    for _ in range(4):
        a = np.stack([2 * x[keep], 2 * y[keep], np.ones(keep.sum())], 1)
        (cx, cy, c), *_ = np.linalg.lstsq(a, x[keep] ** 2 + y[keep] ** 2, rcond=None)
        r = math.sqrt(max(c + cx * cx + cy * cy, 1e-12))
        dev = np.abs(np.hypot(x - cx, y - cy) - r)
        mad = 1.4826 * np.median(dev[keep])
        keep = dev <= max(3 * mad, 1.0)
    return float(cx), float(cy), float(r + 0.5)


def sphere_scene(width: int, height: int, center_px, radius_px: float) -> Scene:
    """The scene of a sphere seen at ``center_px`` with ``radius_px`` in a ``width x height``
    photograph: world units are sphere radii, the origin at the image centre."""
    cx, cy = center_px
    if radius_px <= 0:
        raise InputError(f"sphere radius_px must be > 0, got {radius_px:g}")
    return Scene.from_dict({
        "camera": {"width": width, "height": height, "extent": min(width, height) / (2.0 * radius_px)},
        "sphere": {"center": [(cx - width / 2) / radius_px, (height / 2 - cy) / radius_px, 0.0],
                   "radius": 1.0},
        "lights": [{"type": "directional", "direction": [0, 0, 1], "irradiance": 1.0}],
    }, "dataset sphere")


def _directional(direction, color=(1.0, 1.0, 1.0)) -> Light:
    return Light("directional", tuple(float(c) for c in color), direction=tuple(float(v) for v in direction),
                 irradiance=1.0)


def _lit_region(views) -> np.ndarray:
    brightest = np.max([v.image.pixels.mean(-1) for v in views], axis=0)
    return brightest > 0.05 * float(brightest.max())


def _place_sphere(views, mask, sphere_spec, camera_spec, where) -> Scene:
    h, w = views[0].image.shape
    if sphere_spec is not None and not isinstance(sphere_spec, dict):
        raise InputError(f"{where}: sphere must be an object with center_px and radius_px (or center and radius)")
    if sphere_spec and "center_px" in sphere_spec:
        if camera_spec:
            raise InputError(f"{where}: with the sphere in pixels the camera follows from it; drop \"camera\"")
        unknown = sorted(set(sphere_spec) - {"center_px", "radius_px"})
        if unknown:
            raise InputError(f"{where}: sphere has unknown field {unknown[0]!r} beside center_px; "
                             "allowed: center_px, radius_px")
        center, r = sphere_spec["center_px"], sphere_spec.get("radius_px")
        if not (isinstance(center, list) and len(center) == 2 and all(_is_number(v) for v in center)):
            raise InputError(f"{where}: sphere.center_px must be [x, y], two finite numbers of pixels, "
                             f"got {_show(center)}")
        if "radius_px" not in sphere_spec:
            raise InputError(f"{where}: missing field sphere.radius_px; add the sphere's radius in pixels")
        if not _is_number(r):
            raise InputError(f"{where}: sphere.radius_px must be a finite number of pixels, got {_show(r)}")
        if r <= 0:
            raise InputError(f"{where}: sphere.radius_px must be > 0, got {r:g}")
        return sphere_scene(w, h, (float(center[0]), float(center[1])), float(r))
    if camera_spec is not None and (not isinstance(camera_spec, dict) or {"width", "height"} & set(camera_spec)):
        raise InputError(f"{where}: camera may hold extent and exposure only (its size is the images' size)")
    if sphere_spec:   # world units, as in a scene file
        scene = _parse_scene({"camera": {"width": w, "height": h, **(camera_spec or {})},
                              "sphere": sphere_spec,
                              "lights": [{"type": "directional", "direction": [0, 0, 1], "irradiance": 1}]},
                             where)
        return scene
    region = mask if mask is not None else _lit_region(views)
    cx, cy, r = fit_circle(region)
    return sphere_scene(w, h, (cx, cy), r)


def _is_number(value) -> bool:
    return isinstance(value, (int, float)) and not isinstance(value, bool) and _finite(value)


def _check_views(views, where):
    shapes = {v.image.shape for v in views}
    if len(shapes) > 1:
        raise InputError(f"{where}: the images have different sizes {sorted(shapes)}; all must be the same")


def _load_diligent(folder: str, encoding) -> Dataset:
    names_path = os.path.join(folder, "filenames.txt")
    if not os.path.exists(names_path):
        raise InputError(f"{folder} has no filenames.txt: not a DiLiGenT folder; add filenames.txt "
                         "(one image per line) or pass a dataset JSON")
    names = read_lines(names_path, "image list")
    if not names:
        raise InputError(f"{names_path} lists no image; add one image name per line")
    directions = read_directions(os.path.join(folder, "light_directions.txt"))
    if len(directions) != len(names):
        raise InputError(f"{folder}: {len(directions)} light directions for {len(names)} images; "
                         "light_directions.txt needs one line per image of filenames.txt")
    intensities = np.ones((len(names), 3))
    ipath = os.path.join(folder, "light_intensities.txt")
    if os.path.exists(ipath):
        try:
            intensities = np.loadtxt(ipath, ndmin=2).reshape(-1, 3)
        except ValueError:
            raise InputError(f"{ipath} must hold three numbers r g b per line") from None
        if len(intensities) != len(names) or np.any(intensities <= 0):
            raise InputError(f"{ipath}: expected {len(names)} lines of three positive numbers, "
                             f"got {len(intensities)} lines")
    views = []
    for name, d, rgb in zip(names, directions, intensities):
        path = os.path.join(folder, name)
        if not os.path.exists(path):
            raise InputError(f"image {name} listed in filenames.txt is missing from {folder}; add it "
                             "or remove its line")
        img = read_image(path, encoding=encoding or "linear")
        img = dataclasses.replace(img, pixels=(img.pixels / rgb).astype(np.float32))
        views.append(View(name, img, (_directional(d),)))
    _check_views(views, folder)
    mpath = os.path.join(folder, "mask.png")
    mask = read_mask(mpath, views[0].image.shape) if os.path.exists(mpath) else None
    return Dataset(tuple(views), _place_sphere(views, mask, None, None, folder), mask, folder)


_DATASET_FIELDS = {"images", "encoding", "mask", "sphere", "camera"}


def _load_json(path: str, encoding) -> Dataset:
    try:
        with open(path, encoding="utf-8") as f:
            data = load_json(f.read(), path)
    except json.JSONDecodeError as e:
        raise InputError(f"dataset file {path} is not valid JSON (line {e.lineno}: {e.msg}); fix the syntax") from None
    except (OSError, UnicodeDecodeError) as e:
        raise InputError(f"cannot read dataset file {path} ({e}); pass a readable UTF-8 JSON file") from None
    if not isinstance(data, dict) or not isinstance(data.get("images"), list) or not data["images"]:
        raise InputError(f"{path}: a dataset needs \"images\": a non-empty list of {{\"file\", \"lights\"}}")
    unknown = sorted(set(data) - _DATASET_FIELDS)
    if unknown:
        raise InputError(f"{path}: unknown field {unknown[0]!r}; allowed: {', '.join(sorted(_DATASET_FIELDS))}")
    if data.get("encoding") not in (None, "srgb", "linear"):
        raise InputError(f"{path}: encoding must be \"srgb\" or \"linear\", got {_show(data['encoding'])}")
    base = os.path.dirname(os.path.abspath(path))
    encoding = encoding or data.get("encoding")
    images = []
    for i, entry in enumerate(data["images"]):
        if not isinstance(entry, dict) or not isinstance(entry.get("file"), str) or "lights" not in entry:
            raise InputError(f"{path}: images[{i}] needs \"file\" (a path) and \"lights\"")
        extra = sorted(set(entry) - {"file", "lights"})
        if extra:
            raise InputError(f"{path}: images[{i}] has unknown field {extra[0]!r}; allowed: file, lights")
        file = os.path.join(base, entry["file"])
        if not os.path.isfile(file):
            raise InputError(f"{path}: images[{i}] file {entry['file']} does not exist; check the path")
        images.append((entry["file"], read_image(file, encoding=encoding), entry["lights"]))
    views = [View(name, image, ()) for name, image, _ in images]
    _check_views(views, path)
    mask = None
    if data.get("mask") is not None:
        if not isinstance(data["mask"], str):
            raise InputError(f"{path}: mask must be the path of a mask image, got {_show(data['mask'])}")
        if not os.path.isfile(os.path.join(base, data["mask"])):
            raise InputError(f"{path}: mask {data['mask']} does not exist; check the path")
        mask = read_mask(os.path.join(base, data["mask"]), views[0].image.shape)
    scene = _place_sphere(views, mask, data.get("sphere"), data.get("camera"), path)
    sphere = {"center": list(scene.sphere.center), "radius": scene.sphere.radius}
    views = [dataclasses.replace(v, lights=_parse_scene({"sphere": sphere, "lights": lights},
                                                        f"{path}: images[{i}]").lights)
             for i, (v, (_, _, lights)) in enumerate(zip(views, images))]
    return Dataset(tuple(views), scene, mask, path)


def load_dataset(path: str | os.PathLike, *, encoding: str | None = None) -> Dataset:
    """Read a DiLiGenT folder or a pbrfit dataset JSON (see the module docstring)."""
    path = os.fspath(path)
    if os.path.isdir(path):
        return _load_diligent(path, encoding)
    if not os.path.exists(path):
        raise InputError(f"dataset {path} does not exist; pass a DiLiGenT folder or a dataset JSON")
    return _load_json(path, encoding)


# --- fitting ------------------------------------------------------------------------------

def _samples(dataset: Dataset, view_ids, edge: float, max_samples: int):
    """Flat samples (pixel x view): targets, 0/1 validity, incidence, per-view bookkeeping."""
    scene = dataset.scene
    geom = pixel_geometry(scene)
    # distance from the sphere's centre in radii, as seen by the camera: |(n_x, n_y)|
    keep = geom.mask & (np.hypot(geom.normal[..., 0], geom.normal[..., 1]) <= edge)
    if dataset.mask is not None:
        keep &= dataset.mask
    n_pix = int(keep.sum())
    if n_pix == 0:
        raise InputError("no pixel of the sphere is left to fit (check the mask and the sphere's position)")
    stride = max(1, math.ceil(math.sqrt(n_pix * len(view_ids) / max_samples)))
    grid = np.zeros_like(keep)
    grid[::stride, ::stride] = True
    idx = np.flatnonzero(keep & grid)
    normal, position = geom.normal.reshape(-1, 3)[idx], geom.position.reshape(-1, 3)[idx]
    n_lights = max(len(dataset.views[v].lights) for v in view_ids)
    targets, valid, incs, clipped = [], [], [], []
    for v in view_ids:
        view = dataset.views[v]
        lights = list(view.lights) + [Light("directional", (0.0, 0.0, 0.0), direction=(0.0, 0.0, 1.0),
                                            irradiance=0.0)] * (n_lights - len(view.lights))
        la = light_arrays(Scene(scene.camera, scene.sphere, tuple(lights)))
        inc = incidence_kept(normal, position, la)
        if not np.any((np.asarray(inc.n_dot_l) > 0) & (np.asarray(inc.radiance).max(-1) > 0)):
            raise InputError(f"{dataset.source}: no light of {view.name} reaches a visible pixel of the sphere "
                             "(each is behind it or has zero power): nothing to fit; fix its lights or leave "
                             "the image out")
        incs.append(inc)
        t = view.image.pixels.reshape(-1, 3)[idx]
        c = view.image.clipped.ravel()[idx]
        if not np.all(np.isfinite(t)):
            raise InputError(f"image {view.name} has NaN or Inf pixels on the sphere; repair it")
        targets.append(t)
        valid.append((~c).astype(np.float32))
        clipped.append(int(c.sum()))
    import jax
    inc = jax.tree_util.tree_map(lambda *a: np.concatenate([np.asarray(x) for x in a]), *incs)
    return np.concatenate(targets), np.concatenate(valid), inc, len(idx), clipped


def _lambertian(target, valid, inc):
    """The baseline: Lambertian shading with a free RGB scale (albedo x exposure), in closed form."""
    basis = np.sum(np.asarray(inc.radiance) * np.asarray(inc.n_dot_l)[..., None], axis=-2) / np.pi
    w = valid[:, None]
    return np.sum(w * basis * target, 0) / np.maximum(np.sum(w * basis * basis, 0), 1e-30), basis


def _relative_rms(pred, target, valid) -> float:
    w = valid[:, None] > 0
    den = float(np.sum(np.square(target) * w))
    return float(np.sqrt(np.sum(np.square(pred - target) * w) / den)) if den > 0 else float("nan")


def fit_dataset(dataset: Dataset, *, model: str = "metallic", geometry: str = "schlick-ggx",
                scale: str = "exposure", loss: str = "huber", holdout: float = 0.0, seed: int = 0,
                edge: float = 0.95, max_samples: int = 60000, max_steps: int = 256) -> FitResult:
    """Fit one material to all images of ``dataset`` jointly.

    ``scale``: camera unknowns (``"exposure"`` by default: photographs rarely know their
    lights' absolute intensity; ``"white-balance"`` adds one factor per channel; ``"none"``
    trusts the lights). ``loss``: ``"huber"`` by default, robust to interreflections, dust and
    misregistered edges; ``"linear"`` or ``"cauchy"``. ``holdout``: the fraction of images left
    out of the fit (chosen with ``seed``) and predicted instead; the result's ``holdout`` then
    reports the relative RMS error on them beside a Lambertian fit's.
    """
    start = time.perf_counter()
    check_options(model, geometry, scale, loss)
    n = len(dataset.views)
    if not 0.0 <= holdout < 1.0:
        raise InputError(f"--holdout must be in [0, 1), got {holdout:g}")
    if not 0.0 < edge <= 1.0:
        raise InputError(f"edge must be in (0, 1], got {edge:g}")
    test = []
    if holdout > 0:
        n_test = min(max(1, round(holdout * n)), n - 1)
        if n < 2:
            raise InputError("--holdout needs at least two images; add images or drop --holdout")
        test = sorted(np.random.default_rng(seed).permutation(n)[:n_test].tolist())
    train = [i for i in range(n) if i not in test]
    target, valid, inc, n_pix, clipped = _samples(dataset, train, edge, max_samples)
    if valid.sum() < 10:
        raise InputError("fewer than 10 usable sphere pixels in the images (clipped or masked out)")
    if not np.any(target[valid > 0] > 0):
        raise InputError("the images are black on every usable sphere pixel: nothing to fit")
    coarse = _coarse(len(target))
    sol = _fit_samples(target, valid, inc, coarse, model=model, geometry=geometry, scale=scale,
                       loss=loss, max_steps=max_steps)
    images = []
    for j, v in enumerate(train):
        sl = slice(j * n_pix, (j + 1) * n_pix)
        images.append(_image_stats(dataset.views[v].name, "fit", sol.residual[sl], target[sl], valid[sl],
                                   clipped[j]))
    holdout_info = None
    if test:
        import jax.numpy as jnp
        t_target, t_valid, t_inc, t_pix, t_clipped = _samples(dataset, test, edge, max_samples)
        pred = np.asarray(_predict(jnp.asarray(sol.p, jnp.float32), shading_terms(t_inc), model, geometry)).T * sol.k
        coef, _ = _lambertian(target, valid, inc)
        _, t_basis = _lambertian(t_target, t_valid, t_inc)
        lam = t_basis * coef
        for j, v in enumerate(test):
            sl = slice(j * t_pix, (j + 1) * t_pix)
            images.append(_image_stats(dataset.views[v].name, "held out", pred[sl] - t_target[sl],
                                       t_target[sl], t_valid[sl], t_clipped[j]))
        holdout_info = {"fraction": holdout, "seed": seed,
                        "test_images": [dataset.views[v].name for v in test],
                        "relative_rms": _relative_rms(pred, t_target, t_valid),
                        "lambertian_relative_rms": _relative_rms(lam, t_target, t_valid)}
    return make_result(sol, model=model, geometry=geometry, scale=scale, loss=loss,
                       n_clipped=int(sum(clipped)), seconds=time.perf_counter() - start,
                       images=tuple(images), holdout=holdout_info)


def _image_stats(name, role, residual, target, valid, n_clipped) -> dict[str, Any]:
    w = valid > 0
    return {"file": name, "role": role, "pixels": int(w.sum()), "clipped": n_clipped,
            "rms": float(np.sqrt(np.mean(np.square(residual[w])))) if w.any() else None,
            "relative_rms": _relative_rms(residual + target, target, valid)}
