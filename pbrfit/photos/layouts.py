"""Photograph datasets: one sphere under many lights, read from their layouts on disk.

Three layouts are read by :func:`load_dataset` (and ``pbrfit fit DIR``):

* **DiLiGenT** (the photometric-stereo standard), a folder with ``filenames.txt`` (one image
  name per line), ``light_directions.txt`` (one unit vector per line, camera coordinates: x
  right, y up, z towards the camera), optionally ``light_intensities.txt`` (RGB per image; the
  pixels are divided by them) and ``mask.png``. Images are linear (16-bit PNG) unless told
  otherwise or a PNG records sRGB (:func:`~pbrfit.imageio.read_image`'s ``default``);
  ``Normal_gt.mat`` or ``normals.exr`` beside them is the object's normal map
  (:mod:`pbrfit.normals`), fitted in place of a sphere. Each light is directional with
  irradiance 1; or, with ``light_positions.txt`` instead (near lights: one ``x y z`` per
  line, in the dataset's world units, below), a point light of intensity 1 there, an LED
  when ``light_axes.txt`` gives its facing ``x y z`` and optionally its ``falloff`` (a 4th
  number, default 1: ``cos^falloff``) per line.
* **pbrfit's dataset JSON**::

      {"images": [{"file": "a.png", "lights": [LIGHT, ...]}, ...],
       "encoding": "srgb",
       "mask": "mask.png",
       "sphere": {"center_px": [256, 170], "radius_px": 150},
       "camera": {...}}

  with lights as in scene files. Paths are relative to the JSON file.
* **CSE 455** (the University of Washington course's photometric-stereo sets): a folder of
  ``NAME.0.EXT``, ``NAME.1.EXT``, ... and ``NAME.mask.EXT``, with ``lights.txt`` (a count,
  then one direction per image, in the folder or beside it); intensities equal; linear unless
  told otherwise (or a PNG records sRGB). The images are numbered from 0 without a gap (they take the directions in
  the order of their numbers), and the count is that of the directions and of the images.

A light direction that points away from the camera (z < 0 in camera coordinates) lights at most
a crescent at the sphere's edge: loading warns of it (an :class:`~pbrfit.errors.InputWarning`
naming the line), and refuses one that points straight away (it lights nothing visible). An
image black on the sphere (its light did not fire) is left out with a warning naming it
(:attr:`Dataset.left_out`); a set whose integer images are not all read in one encoding (each
as its file records, else in the layout's default) warns, naming the fewer.

The sphere is placed, in this order of preference, from ``sphere.center_px``/``radius_px``
(pixels; x right, y down from the image's top-left corner), from a scene-style ``sphere`` and
``camera`` in world units, from a least-squares circle fit to the mask's boundary (robust to a
ragged mask), or from the images' lit region. With a sphere in pixels, world units are sphere
radii from the image centre (x right, y up), which is where point lights are given.

"""

from __future__ import annotations

import dataclasses
import glob
import json
import math
import os
import re
import warnings

import numpy as np

from ..choices import ENCODING_NAMES
from ..errors import InputError, InputWarning
from ..files import missing, numbered_lines, read_lines
from ..imageio import Image, read_image, read_mask
from ..normals import NORMAL_FILES, NormalMap, read_depth, read_normals
from ..scene import Light, Scene, load_json, parse_scene, show_json
from .sphere import place_sphere

__all__ = ["Dataset", "View", "load_dataset", "numbered_images", "read_directions", "read_rows"]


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
    #: True when the dataset gave the sphere; False when it was found from the mask or the
    #: images (then a fit may refine it, :func:`pbrfit.photos.refine.refine_sphere`).
    sphere_given: bool = True
    #: A known surface instead of the sphere (:mod:`pbrfit.normals`): its normal map and
    #: optionally the world z of each pixel (for point lights).
    normals: NormalMap | None = None
    depth: np.ndarray | None = None
    #: The images of the set left out of its views, each ``(name, why)``: a black image (its
    #: light did not fire) fits nothing and pulled the fit off.
    left_out: tuple[tuple[str, str], ...] = ()

    def with_normals(self, normals, depth=None) -> Dataset:
        """The dataset with a known surface: ``normals`` a path (:func:`~pbrfit.normals.read_normals`),
        an ``(H, W, 3)`` array or a :class:`~pbrfit.normals.NormalMap`; ``depth`` a path or an
        ``(H, W)`` array of world z."""
        shape = self.views[0].image.shape
        if isinstance(normals, (str, os.PathLike)):
            normals = read_normals(normals, shape)
        elif not isinstance(normals, NormalMap):
            normals = NormalMap.from_array(normals)
        normals.check_shape(shape)
        if isinstance(depth, (str, os.PathLike)):
            depth = read_depth(depth, shape)
        return dataclasses.replace(self, normals=normals, depth=None if depth is None else np.asarray(depth, float),
                                   sphere_given=True)

    @classmethod
    def from_arrays(cls, images, lights, *, normals=None, mask=None, depth=None, name: str = "arrays") -> Dataset:
        """A dataset built in memory: ``images`` ``(V, H, W, 3)`` linear radiance (or a list of
        :class:`~pbrfit.imageio.Image`), ``lights`` one entry per image (a
        :class:`~pbrfit.scene.Light`, a list of them, or a unit direction ``(3,)``: a
        directional light of irradiance 1), ``mask`` ``(H, W)`` bool, and ``normals`` (as
        :meth:`with_normals`; without them, the sphere is found from the mask or the lit region)."""
        if len(images) == 0 or len(images) != len(lights):
            raise InputError(f"Dataset.from_arrays got {len(images)} images and {len(lights)} lights; pass one "
                             "light (or list of lights) per image")
        views = []
        for i, (img, light) in enumerate(zip(images, lights)):
            if not isinstance(img, Image):
                pixels = np.asarray(img, np.float32)
                img = Image(pixels, np.zeros(pixels.shape[:2], bool), 32, "linear", f"{name}[{i}]")
            if isinstance(light, Light):
                light = (light,)
            elif not isinstance(light, (list, tuple)) or not all(isinstance(x, Light) for x in light):
                light = (_directional(np.asarray(light, float)),)
            views.append(View(f"{name}[{i}]", img, tuple(light)))
        _check_views(views, name)
        mask = None if mask is None else np.asarray(mask, bool)
        out = cls(tuple(views), place_sphere(views, mask, None, None, name), mask, name, sphere_given=False)
        return out if normals is None else out.with_normals(normals, depth)


def read_directions(path: str) -> np.ndarray:
    """Unit light directions, one ``x y z`` per line (a first line holding only the count, as
    in the CSE 455 sets, is checked against the directions that follow it and skipped). Raises
    :class:`InputError` naming the bad line."""
    return _direction_lines(path)[0]


def _direction_lines(path: str) -> tuple[np.ndarray, list[int]]:
    """:func:`read_directions` and the line number of each direction in the file."""
    lines = [(i, line.split()) for i, line in numbered_lines(path, "light file")]
    if lines and len(lines[0][1]) == 1:
        (i, (text,)), lines = lines[0], lines[1:]
        try:
            count = float(text)
        except ValueError:
            count = math.nan
        if not count.is_integer() or count < 0:
            raise InputError(f"{path}, line {i}: expected the count of the directions below it (a whole number) "
                             f"or three numbers x y z, got {text!r}")
        if int(count) != len(lines):
            raise InputError(f"{path}, line {i}: the count says {int(count)} lights but {len(lines)} directions "
                             "follow it; give one direction per image and their count on the first line")
    rows = []
    for i, parts in lines:
        try:
            v = [float(x) for x in parts]
        except ValueError:
            v = []
        if len(v) != 3 or not all(map(math.isfinite, v)) or not any(v):
            raise InputError(f"{path}, line {i}: expected three numbers x y z of a non-zero direction, "
                             f"got {' '.join(parts)!r}")
        rows.append(v)
    d = np.asarray(rows, float).reshape(-1, 3)
    return d / np.linalg.norm(d, axis=1, keepdims=True), [i for i, _ in lines]


def _warn_away(where: list[str], directions, towards_camera=(0.0, 0.0, 1.0)) -> None:
    """An :class:`InputWarning` naming the first of the lights ``directions`` ``(V, 3)`` that
    point away from the camera (``where[k]`` says where light ``k`` was given): such a light
    lights only a crescent at the sphere's limb, and is most likely a sign error; one that points
    straight away lights no visible point of the sphere, and is refused."""
    cos = np.asarray(directions, float).reshape(-1, 3) @ np.asarray(towards_camera, float)
    behind = np.flatnonzero(cos < -1 + 1e-6)       # a crescent under a millionth of the radius wide
    if len(behind):
        raise InputError(f"{where[behind[0]]}: the light points straight away from the camera (z = -1 in camera "
                         "coordinates: x right, y up, z towards the camera) and lights no visible point of the "
                         "sphere; check the sign of z, or leave the image out")
    away = np.flatnonzero(cos < 0)
    if not len(away):
        return
    more = f" (and {len(away) - 1} more)" if len(away) > 1 else ""
    warnings.warn(f"{where[away[0]]}: the light points away from the camera (z = {cos[away[0]]:.3f} < 0 in camera "
                  f"coordinates: x right, y up, z towards the camera){more}; it lights at most a crescent at the "
                  "sphere's edge: check the sign of z", InputWarning, stacklevel=3)


def read_rows(path: str, what: str, widths=(3,), check=math.isfinite) -> list[list[float]]:
    """Rows of numbers, one per line, of one of ``widths`` numbers each passing ``check``;
    an :class:`InputError` names the first bad line and what it should hold."""
    rows = []
    for i, line in numbered_lines(path, "light file"):
        try:
            v = [float(x) for x in line.split()]
        except ValueError:
            v = []
        if len(v) not in widths or not all(map(check, v)):
            raise InputError(f"{path}, line {i}: expected {what}, got {line.strip()!r}")
        rows.append(v)
    return rows


def _near_lights(folder: str, n: int) -> list[dict] | None:
    """The point lights of ``light_positions.txt`` (LEDs with ``light_axes.txt``) as scene
    lights, or None when the folder has no positions."""
    ppath, apath = os.path.join(folder, "light_positions.txt"), os.path.join(folder, "light_axes.txt")
    if not os.path.exists(ppath):
        if os.path.exists(apath):
            raise InputError(f"{folder} has light_axes.txt but no light_positions.txt; LED axes need the LEDs' "
                             "positions (one x y z per line)")
        return None
    positions = read_rows(ppath, "three finite numbers x y z (a light's position)")
    lights = [{"type": "point", "position": p, "intensity": 1.0} for p in positions]
    if os.path.exists(apath):
        axes = read_rows(apath, "x y z of an LED's facing and optionally its falloff (4 finite numbers)", (3, 4))
        if len(axes) != len(positions):
            raise InputError(f"{apath}: {len(axes)} lines for {len(positions)} light positions; one per light")
        for light, a in zip(lights, axes):
            light.update(axis=a[:3], falloff=a[3] if len(a) == 4 else 1.0)
    if len(lights) != n:
        raise InputError(f"{folder}: {len(lights)} light positions for {n} images; light_positions.txt needs one "
                         "line per image of filenames.txt")
    return lights


def read_intensities(path: str) -> np.ndarray:
    """RGB light intensities, one ``r g b`` per line, each finite and > 0. Raises
    :class:`InputError` naming the bad line (a line of six numbers is not two lights)."""
    rows = read_rows(path, "three finite numbers r g b > 0", check=lambda x: math.isfinite(x) and x > 0)
    return np.asarray(rows, float).reshape(-1, 3)


def _directional(direction, color=(1.0, 1.0, 1.0)) -> Light:
    return Light("directional", tuple(float(c) for c in color), direction=tuple(float(v) for v in direction),
                 irradiance=1.0)


def _check_views(views, where):
    first = views[0]
    other = next((v for v in views if v.image.shape != first.image.shape), None)
    if other is not None:
        (h, w), (h0, w0) = other.image.shape, first.image.shape
        raise InputError(f"{where}: image {other.name} is {w}x{h} but {first.name} is {w0}x{h0}; all images must "
                         "be the same size: crop or scale it to match, or leave it out")


def _load_diligent(folder: str, encoding) -> Dataset:
    names_path = os.path.join(folder, "filenames.txt")
    if not os.path.exists(names_path):
        numbered = sorted(n for n in os.listdir(folder) if re.fullmatch(r"[^.]+\.\d+\.[A-Za-z0-9]+", n))
        if numbered:            # the CSE 455 layout, its mask missing
            stem, _, ext = numbered[0].split(".")
            raise InputError(f"{folder} has numbered images ({numbered[0]}, ...) but no {stem}.mask.{ext} beside "
                             f"them (the CSE 455 layout); add the sphere's mask as {stem}.mask.{ext} (white on the "
                             "sphere), or list the images in filenames.txt (DiLiGenT), or pass a dataset JSON")
        if os.path.isfile(os.path.join(folder, "dataset.json")):
            raise InputError(f"{folder} has no filenames.txt (not a DiLiGenT folder) but holds dataset.json; pass "
                             f"{os.path.join(folder, 'dataset.json')} (the dataset JSON) instead of the folder")
        raise InputError(f"{folder} has no filenames.txt: not a DiLiGenT folder; add filenames.txt "
                         "(one image per line) or pass a dataset JSON")
    names = read_lines(names_path, "image list")
    if not names:
        raise InputError(f"{names_path} lists no image; add one image name per line")
    near = _near_lights(folder, len(names))
    dpath = os.path.join(folder, "light_directions.txt")
    directions, lines = _direction_lines(dpath) if near is None else (np.zeros((len(names), 3)), [])
    if len(directions) != len(names):
        raise InputError(f"{folder}: {len(directions)} light directions for {len(names)} images; "
                         "light_directions.txt needs one line per image of filenames.txt")
    if near is None:
        _warn_away([f"{dpath}, line {i} ({name})" for i, name in zip(lines, names)], directions)
    intensities = np.ones((len(names), 3))
    ipath = os.path.join(folder, "light_intensities.txt")
    if os.path.exists(ipath):
        intensities = read_intensities(ipath)
        if len(intensities) != len(names):
            raise InputError(f"{ipath}: {len(intensities)} lines for {len(names)} images; "
                             "light_intensities.txt needs one line r g b per image of filenames.txt")
    views = []
    for name, d, rgb in zip(names, directions, intensities):
        path = os.path.join(folder, name)
        if not os.path.exists(path):
            raise InputError(f"image {name} listed in filenames.txt is missing from {folder}; add it "
                             "or remove its line")
        img = read_image(path, encoding=encoding, default="linear")
        img = dataclasses.replace(img, pixels=(img.pixels / rgb).astype(np.float32))
        views.append(View(name, img, () if near else (_directional(d),)))
    _check_views(views, folder)
    mpath = os.path.join(folder, "mask.png")
    mask = read_mask(mpath, views[0].image.shape) if os.path.exists(mpath) else None
    scene = place_sphere(views, mask, None, None, folder)
    if near:
        sphere = {"center": list(scene.sphere.center), "radius": scene.sphere.radius}
        views = [dataclasses.replace(v, lights=parse_scene({"sphere": sphere, "lights": [light]},
                                                            f"{folder}/light_positions.txt, line {i + 1}").lights)
                 for i, (v, light) in enumerate(zip(views, near))]
    out = Dataset(tuple(views), scene, mask, folder, sphere_given=False)
    known = next((os.path.join(folder, f) for f in NORMAL_FILES if os.path.exists(os.path.join(folder, f))), None)
    return out if known is None else out.with_normals(known)


_DATASET_FIELDS = {"images", "encoding", "mask", "sphere", "camera"}


def _load_json(path: str, encoding) -> Dataset:
    try:
        with open(path, encoding="utf-8-sig") as f:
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
        raise InputError(f"{path}: encoding must be \"srgb\" or \"linear\", got {show_json(data['encoding'])}")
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
            raise InputError(f"{path}: mask must be the path of a mask image, got {show_json(data['mask'])}")
        if not os.path.isfile(os.path.join(base, data["mask"])):
            raise InputError(f"{path}: mask {data['mask']} does not exist; check the path")
        mask = read_mask(os.path.join(base, data["mask"]), views[0].image.shape)
    scene = place_sphere(views, mask, data.get("sphere"), data.get("camera"), path)
    sphere = {"center": list(scene.sphere.center), "radius": scene.sphere.radius}
    views = [dataclasses.replace(v, lights=parse_scene({"sphere": sphere, "lights": lights},
                                                        f"{path}: images[{i}]").lights)
             for i, (v, (_, _, lights)) in enumerate(zip(views, images))]
    given = [(f"{path}: images[{i}] ({v.name}), lights[{j}]", light.direction) for i, v in enumerate(views)
             for j, light in enumerate(v.lights) if light.type == "directional"]
    cam = scene.camera
    towards = (0.0, 0.0, 1.0) if cam.projection != "perspective" else np.subtract(cam.position, scene.sphere.center)
    _warn_away([w for w, _ in given], [d for _, d in given], towards / np.linalg.norm(towards))
    intrinsics = isinstance(data.get("camera"), dict) and "focal_px" in data["camera"]   # the sphere from its cone
    return Dataset(tuple(views), scene, mask, path, sphere_given=data.get("sphere") is not None or intrinsics)


BLACK = "a black image: no pixel above 0 on the sphere"


def _without_black(dataset: Dataset) -> Dataset:
    """The dataset without its black images (no pixel above 0 in the mask, or anywhere without
    one: a light that did not fire), with an :class:`InputWarning` naming them; refused when
    every image is black."""
    where = dataset.mask if dataset.mask is not None else slice(None)
    black = [v.name for v in dataset.views if not np.any(v.image.pixels[where] > 0)]
    if not black:
        return dataset
    if len(black) == len(dataset.views):
        raise InputError(f"{dataset.source}: every image is black (no pixel above 0 on the sphere); check the "
                         "exposure and that the lights fired")
    them = ", ".join(black[:5]) + (f" and {len(black) - 5} more" if len(black) > 5 else "")
    one = len(black) == 1
    warnings.warn(f"{dataset.source}: {them} {'is' if one else 'are'} black (no pixel above 0 on the sphere: did "
                  f"{'its light' if one else 'their lights'} fire?) and left out of the fit; retake "
                  f"{'it' if one else 'them'}, or remove {'it and its light' if one else 'them and their lights'} "
                  "from the set", InputWarning, stacklevel=3)
    return dataclasses.replace(dataset, views=tuple(v for v in dataset.views if v.name not in black),
                               left_out=tuple((name, BLACK) for name in black))


def _whole_images(dataset: Dataset) -> None:
    """Refuse a set with an image that holds only part of its display window (an EXR whose data
    window is smaller): a set's samples, its sphere's refinement and its maps take every pixel
    of every image, and the pixels it lacks would be fitted as black."""
    for v in dataset.views:
        if v.image.covered is not None:
            h, w = v.image.shape
            raise InputError(f"{dataset.source}: image {v.name} holds {int(v.image.covered.sum())} of its {w}x{h} "
                             "pixels (its data window is smaller than its display window); a photo set takes whole "
                             "images: write it uncropped")


def _warn_mixed(dataset: Dataset) -> None:
    """An :class:`InputWarning` where the set's integer images are not all read in one encoding
    (as each file records, else in the layout's default): the fewer named."""
    groups: dict[str, list[str]] = {}
    for v in dataset.views:
        if v.image.bits < 32:
            groups.setdefault(v.image.encoding, []).append(v.name)
    if len(groups) < 2:
        return
    few, most = sorted(groups, key=lambda e: (len(groups[e]), e != "srgb"))
    them = ", ".join(groups[few][:5]) + (f" and {len(groups[few]) - 5} more" if len(groups[few]) > 5 else "")
    warnings.warn(f"{dataset.source}: the images are not all read in one encoding: {them} as {ENCODING_NAMES[few]}, "
                  f"the other {len(groups[most])} as {ENCODING_NAMES[most]} (as each file records, else the layout's "
                  f"default); if they were all saved alike, pass --encoding {most} (or --encoding {few})", InputWarning,
                  stacklevel=3)


def numbered_images(folder: str) -> tuple[list[str], str] | None:
    """The CSE 455 layout: ``NAME.0.EXT``, ``NAME.1.EXT``, ... in order of their number, and
    ``NAME.mask.EXT``; None when the folder has no ``NAME.mask.EXT``."""
    masks = sorted(glob.glob(os.path.join(folder, "*.mask.*")))
    if not masks:
        return None
    stem, ext = os.path.basename(masks[0]).split(".mask.")
    numbered = {}
    for path in sorted(glob.glob(os.path.join(folder, f"{glob.escape(stem)}.*.{ext}"))):
        m = re.fullmatch(rf"{re.escape(stem)}\.(\d+)\.{re.escape(ext)}", os.path.basename(path))
        if m and int(m.group(1)) in numbered:
            raise InputError(f"{folder}: {os.path.basename(numbered[int(m.group(1))])} and {os.path.basename(path)} "
                             f"are both image number {int(m.group(1))}; keep one of them")
        if m:
            numbered[int(m.group(1))] = path
    gaps = sorted(set(range(max(numbered, default=-1) + 1)) - set(numbered))
    other = sorted(glob.glob(os.path.join(folder, f"{glob.escape(stem)}.{gaps[0]}.*"))) if gaps else []
    if other:
        raise InputError(f"{folder}: {stem}.{gaps[0]}.{ext} is missing, but {os.path.basename(other[0])} is there: "
                         f"the images are read with the mask's extension ({stem}.mask.{ext}); save it as "
                         f"{stem}.{gaps[0]}.{ext} like the others")
    if gaps:
        more = f" (and {len(gaps) - 1} more numbers)" if len(gaps) > 1 else ""
        raise InputError(f"{folder}: {stem}.{gaps[0]}.{ext} is missing{more}: the images are numbered 0 to "
                         f"{max(numbered)} and take the directions of lights.txt in that order, so the later ones "
                         "would take the wrong lights; add it, or renumber the images from 0 without a gap and "
                         "remove its direction from lights.txt")
    return [numbered[k] for k in sorted(numbered)], masks[0]


def _load_cse455(folder: str, listing, encoding) -> Dataset:
    images, mask_path = listing
    if not images:
        raise InputError(f"{folder} has {os.path.basename(mask_path)} but no numbered image beside it; add "
                         "the images NAME.0.EXT, NAME.1.EXT, ...")
    lights = next((p for p in (os.path.join(folder, "lights.txt"),
                               os.path.join(os.path.dirname(os.path.abspath(folder)), "lights.txt"))
                   if os.path.exists(p)), None)
    if lights is None:
        raise InputError(f"{folder} has no lights.txt (in it or beside it); add one light direction x y z per "
                         "image")
    directions, lines = _direction_lines(lights)
    if len(directions) != len(images):
        raise InputError(f"{folder}: {len(directions)} light directions in {lights} for {len(images)} images "
                         f"(numbered 0 to {len(images) - 1}); give one direction per image, in the order of their "
                         "numbers, and their count on the first line")
    _warn_away([f"{lights}, line {i} ({os.path.basename(p)})" for i, p in zip(lines, images)], directions)
    views = [View(os.path.basename(p), read_image(p, encoding=encoding, default="linear"), (_directional(d),))
             for p, d in zip(images, directions)]
    _check_views(views, folder)
    mask = read_mask(mask_path, views[0].image.shape)
    return Dataset(tuple(views), place_sphere(views, mask, None, None, folder), mask, folder, sphere_given=False)


def load_dataset(path: str | os.PathLike, *, encoding: str | None = None, normals=None, depth=None) -> Dataset:
    """Read a DiLiGenT folder, a CSE 455 folder or a pbrfit dataset JSON (see the module
    docstring); with ``normals`` (and ``depth``), a known surface (:meth:`Dataset.with_normals`)
    in place of the sphere or of the folder's own normal map."""
    path = os.fspath(path)
    if os.path.isdir(path):
        listing = None if os.path.exists(os.path.join(path, "filenames.txt")) else numbered_images(path)
        out = _load_cse455(path, listing, encoding) if listing is not None else _load_diligent(path, encoding)
    elif not os.path.exists(path):
        raise missing(path, "dataset", "pass a DiLiGenT folder or a dataset JSON")
    else:
        out = _load_json(path, encoding)
    _whole_images(out)
    out = _without_black(out)
    _warn_mixed(out)
    if normals is None and depth is not None:
        if out.normals is None:
            raise InputError("--depth places the surface of a normal map; pass --normals FILE too")
        return out.with_normals(out.normals, depth)
    return out if normals is None else out.with_normals(normals, depth)
