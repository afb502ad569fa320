"""The bad-input catalogue: every way an input can be wrong, the exact line pbrfit prints, exit 2.

Each case builds real files (64x64, written with pbrfit.write_image or OpenImageIO), runs
``pbrfit.cli.main`` in-process and checks that stderr is exactly ``pbrfit: error: MESSAGE``
(one line; a regex only where the message quotes the image library), stdout is empty, exit code
2, and that nothing was written: no output file, no temporary left behind, an existing file
byte-identical.

Decisions recorded here (see also the pbrfit.imageio docstring):

* **Channels.** One channel (grey) is accepted and broadcast to RGB. Two channels are grey +
  alpha, four are RGBA; alpha is *ignored* -- it is neither a mask nor a clipping flag, so an
  opaque 16-bit alpha (65535, the maximum code) marks no pixel clipped. Leave pixels out with
  ``--mask``. (test_channels_are_accepted below.)
* **Extensions.** A file whose bytes are another format than its extension says (PNG bytes
  named .exr) is refused and the message names the real format; text or a Git LFS pointer named
  like an image is refused as "not a PNG file" / "a Git LFS pointer".
* **Duplicate JSON keys** are an error naming the field's path (plain ``json`` keeps the last).
* **The camera is orthographic** (it sits at z = +infinity): a light "at the camera" is a light
  on the view axis, which is valid and lights the whole visible disc (test_light_at_the_camera).
"""

import json
import os
import re
import subprocess
import sys
from pathlib import Path

import numpy as np
import OpenImageIO as oiio
import pytest

from pbrfit import Material, default_scene, read_image, render, write_image
from pbrfit.cli import main

GOLD = Material.from_table("gold", 0.5)


@pytest.fixture(scope="module")
def good(tmp_path_factory):
    """Valid inputs shared by every case: the 64x64 scene, an EXR and a dim 16-bit PNG of gold."""
    d = tmp_path_factory.mktemp("good")
    scene = default_scene(64)
    (d / "scene.json").write_text(json.dumps(scene.to_dict()))
    image = render(GOLD, scene)
    write_image(d / "gold.exr", image)
    write_image(d / "gold.png", image / 8)
    return d


def _scene(**changes):
    """The 64x64 default scene as a dict, with ``changes`` applied: ``{"camera.width": 0,
    "lights[0].position": None}`` (None deletes the field)."""
    data = default_scene(64).to_dict()
    for path, value in changes.items():
        obj, key = data, path
        for part in re.findall(r"[^.\[\]]+|\[\d+\]", path)[:-1]:
            obj = obj[int(part[1:-1])] if part.startswith("[") else obj[part]
        key = re.findall(r"[^.\[\]]+|\[\d+\]", path)[-1]
        key = int(key[1:-1]) if key.startswith("[") else key
        if value is None:
            del obj[key]
        else:
            obj[key] = value
    return data


def _write(path, data):
    Path(path).write_text(data if isinstance(data, str) else json.dumps(data))
    return path


def _raw_image(path, data, fmt):
    """Integer or float codes written as they are with OpenImageIO (any channel count)."""
    h, w, c = data.shape
    out = oiio.ImageOutput.create(str(path))
    assert out.open(str(path), oiio.ImageSpec(w, h, c, fmt))
    assert out.write_image(np.ascontiguousarray(data))
    out.close()
    return path


# --- the catalogue ---------------------------------------------------------------------------
#
# A case is a function (tmp, good) -> argv, registered with the exact message it must give
# ("{tmp}" and "{good}" stand for the two folders), or with a regex (re.compile) to fullmatch.

CASES = {}


def case(message, *, xfail=None):
    def register(fn):
        assert fn.__name__ not in CASES, f"two catalogue cases are named {fn.__name__}"
        CASES[fn.__name__] = (fn, message, xfail)
        return fn
    return register


def fit_scene(tmp, good, scene_data, name="s.json"):
    return ["fit", good / "gold.exr", "--scene", _write(tmp / name, scene_data), "--json", tmp / "out.json"]


def fit_image(tmp, good, image, *extra):
    return ["fit", image, "--scene", good / "scene.json", "--json", tmp / "out.json", *extra]


# image files

@case("image file {tmp}/nope.exr does not exist; check the path")
def missing_image(tmp, good):
    return fit_image(tmp, good, tmp / "nope.exr")


@case("image file {tmp}/empty.exr is empty (0 bytes); export the image again")
def zero_byte_exr(tmp, good):
    (tmp / "empty.exr").write_bytes(b"")
    return fit_image(tmp, good, tmp / "empty.exr")


@case("image file {tmp}/empty.png is empty (0 bytes); export the image again")
def zero_byte_png(tmp, good):
    (tmp / "empty.png").write_bytes(b"")
    return fit_image(tmp, good, tmp / "empty.png")


@case(re.compile(r"cannot read image {tmp}/half\.exr \(.+\); the file may be truncated or corrupt"))
def truncated_exr(tmp, good):
    data = (good / "gold.exr").read_bytes()
    (tmp / "half.exr").write_bytes(data[:len(data) // 2])
    return fit_image(tmp, good, tmp / "half.exr")


@case(re.compile(r"cannot read image {tmp}/half\.png \(.+\); the file may be truncated or corrupt"))
def truncated_png(tmp, good):
    data = (good / "gold.png").read_bytes()
    (tmp / "half.png").write_bytes(data[:len(data) // 2])
    return fit_image(tmp, good, tmp / "half.png")


@case(re.compile(r"cannot read image {tmp}/head\.tif \(.+\); pass a complete EXR, HDR, PNG or TIFF file"))
def tiff_header_only(tmp, good):
    write_image(tmp / "full.tif", render(GOLD, default_scene(64)) / 8)
    (tmp / "head.tif").write_bytes((tmp / "full.tif").read_bytes()[:40])
    os.remove(tmp / "full.tif")
    return fit_image(tmp, good, tmp / "head.tif")


@case("image file {tmp}/png.exr holds PNG data but is named .exr; rename it to .png")
def png_bytes_named_exr(tmp, good):
    (tmp / "png.exr").write_bytes((good / "gold.png").read_bytes())
    return fit_image(tmp, good, tmp / "png.exr")


@case("image file {tmp}/exr.png holds EXR data but is named .png; rename it to .exr")
def exr_bytes_named_png(tmp, good):
    (tmp / "exr.png").write_bytes((good / "gold.exr").read_bytes())
    return fit_image(tmp, good, tmp / "exr.png")


@case("image file {tmp}/notes.png is not a PNG file (it does not start with the PNG signature); "
      "export the image again as PNG")
def text_named_png(tmp, good):
    (tmp / "notes.png").write_text("measured on Tuesday\n")
    return fit_image(tmp, good, tmp / "notes.png")


@case("image file {tmp}/junk.png is not a PNG file (it does not start with the PNG signature); "
      "export the image again as PNG")
def png_magic_then_junk(tmp, good):
    (tmp / "junk.png").write_bytes(b"\x89PNG not really")
    return fit_image(tmp, good, tmp / "junk.png")


@case("image file {tmp}/lfs.exr is a Git LFS pointer, not the image; fetch it with git lfs pull")
def git_lfs_pointer(tmp, good):
    (tmp / "lfs.exr").write_text("version https://git-lfs.github.com/spec/v1\noid sha256:ab12\nsize 9\n")
    return fit_image(tmp, good, tmp / "lfs.exr")


@case("{good}/gold.exr holds float linear radiance, which is never sRGB-encoded; drop --encoding "
      "srgb (encoding='srgb' from Python: it applies to PNG and TIFF images)")
def srgb_encoding_for_exr(tmp, good):
    return fit_image(tmp, good, good / "gold.exr", "--encoding", "srgb")


# channels by name: a layered EXR whose colour its names leave open, or do not name

def _exr_channels(path, good, names):
    """gold.exr's pixels in channels of these ``names`` (the first three its R, G, B, then 1s)."""
    pixels = read_image(good / "gold.exr").pixels
    data = np.concatenate([pixels, np.ones(pixels.shape[:2] + (len(names) - 3,), np.float32)], -1)
    spec = oiio.ImageSpec(64, 64, len(names), oiio.FLOAT)
    spec.channelnames = names
    out = oiio.ImageOutput.create(str(path))
    assert out.open(str(path), spec) and out.write_image(np.ascontiguousarray(data))
    out.close()
    return path


@case("{tmp}/aovs.exr holds 2 colour layers (diffuse, specular) and no plain R, G, B, so which to fit is unclear "
      "(its channels: diffuse.R, diffuse.G, diffuse.B, specular.R, specular.G, specular.B); choose one with "
      "--layer NAME (read_image(path, layer=NAME) in Python), e.g. --layer diffuse")
def exr_of_two_colour_layers(tmp, good):
    names = ("diffuse.R", "diffuse.G", "diffuse.B", "specular.R", "specular.G", "specular.B")
    return fit_image(tmp, good, _exr_channels(tmp / "aovs.exr", good, names))


@case("{tmp}/aovs.exr has no layer beauty with R, G, B or Y channels (its colour layers: diffuse, specular; its "
      "channels: diffuse.R, diffuse.G, diffuse.B, specular.R, specular.G, specular.B); pass --layer with one of "
      "its colour layers (layer= in Python)")
def exr_without_the_layer_asked_for(tmp, good):
    names = ("diffuse.R", "diffuse.G", "diffuse.B", "specular.R", "specular.G", "specular.B")
    return fit_image(tmp, good, _exr_channels(tmp / "aovs.exr", good, names), "--layer", "beauty")


@case("{tmp}/normals.exr has no colour channels by name (R, G, B or Y; its channels: N.X, N.Y, N.Z, depth.Z); "
      "export the image's colour as R, G, B channels")
def exr_without_colour_channels(tmp, good):
    return fit_image(tmp, good, _exr_channels(tmp / "normals.exr", good, ("N.X", "N.Y", "N.Z", "depth.Z")))


@case("--layer picks the layer of an image file; a dataset's images are read as their plain R, G, B (or their one "
      "colour layer): export the layer to fit as each image's R, G, B")
def layer_for_a_dataset(tmp, good):
    return [*_dataset(tmp, good), "--layer", "diffuse"]


# sizes

@case("{tmp}/one.exr is 1x1 pixels but the scene's camera is 64x64; pass a scene whose camera "
      "matches the image")
def one_pixel_image(tmp, good):
    write_image(tmp / "one.exr", np.ones((1, 1, 3)))
    return fit_image(tmp, good, tmp / "one.exr")


@case("the sphere covers only 1 pixel of the 1x1 image, fewer than the 10 a fit needs; use a larger image")
def one_pixel_image_and_camera(tmp, good):
    write_image(tmp / "one.exr", np.ones((1, 1, 3)))
    return ["fit", tmp / "one.exr", "--scene", _write(tmp / "s.json", _scene(**{"camera.width": 1,
                                                                                 "camera.height": 1})),
            "--json", tmp / "out.json"]


@case("{tmp}/s.json: camera size 100000x100000 is larger than 8192 pixels on a side; use a smaller image")
def camera_100000_pixels_wide(tmp, good):
    return fit_scene(tmp, good, _scene(**{"camera.width": 100000, "camera.height": None}))


@case("{good}/gold.exr is 64x64 pixels but the scene's camera is 256x256; pass a scene whose camera "
      "matches the image")
def camera_width_missing_defaults_to_256(tmp, good):
    return fit_scene(tmp, good, _scene(**{"camera": None}))


# pixel content

@case("{tmp}/black.exr is black on every usable sphere pixel: nothing to fit; check the exposure and "
      "the lights")
def all_black(tmp, good):
    write_image(tmp / "black.exr", np.zeros((64, 64, 3)))
    return fit_image(tmp, good, tmp / "black.exr")


@case("{tmp}/negated.exr is negative or zero on every usable sphere pixel: linear radiance is never negative; "
      "check the black level and the image's sign")
def all_negative(tmp, good):
    write_image(tmp / "negated.exr", -read_image(good / "gold.exr").pixels)
    return fit_image(tmp, good, tmp / "negated.exr")


@case("only 0 sphere pixels are usable (clipped or masked out); use a darker exposure or a larger mask")
def all_clipped(tmp, good):
    write_image(tmp / "white.png", np.ones((64, 64, 3)))
    return fit_image(tmp, good, tmp / "white.png")


@case("{tmp}/nan.exr has 1 NaN or Inf pixels; repair the image (or mask them out) before fitting")
def nan_pixel(tmp, good):
    pixels = read_image(good / "gold.exr").pixels.copy()
    pixels[30, 30, 1] = np.nan
    write_image(tmp / "nan.exr", pixels)
    return fit_image(tmp, good, tmp / "nan.exr")


@case("{tmp}/inf.exr has 3 NaN or Inf pixels; repair the image (or mask them out) before fitting")
def inf_pixels(tmp, good):
    pixels = read_image(good / "gold.exr").pixels.copy()
    pixels[20, 20:23] = [np.inf, 0.0, -np.inf]
    write_image(tmp / "inf.exr", pixels)
    return fit_image(tmp, good, tmp / "inf.exr")


# scene files: syntax and the file itself

@case("scene file {tmp}/nope.json does not exist; check the path")
def scene_missing(tmp, good):
    return ["fit", good / "gold.exr", "--scene", tmp / "nope.json"]


@case("scene file {tmp}/s.json is not valid JSON (line 1, column 2: Expecting property name enclosed "
      "in double quotes); fix the syntax")
def scene_invalid_json(tmp, good):
    return fit_scene(tmp, good, "{oops")


@case("cannot read scene file {tmp}/s.json ('utf-8' codec can't decode byte 0xe9 in position 16: "
      "invalid continuation byte); pass a readable UTF-8 JSON file")
def scene_not_utf8(tmp, good):
    (tmp / "s.json").write_bytes('{"lights": ["caf\xe9"]}'.encode("latin-1"))
    return ["fit", good / "gold.exr", "--scene", tmp / "s.json"]


@case("{tmp}/s.json: scene must be a JSON object, got list")
def scene_not_an_object(tmp, good):
    return fit_scene(tmp, good, [1, 2])


# scene files: every field missing, mistyped, out of range, duplicated, unknown

SCENE_FIELDS = [
    # missing (camera and sphere fields have defaults; a light's fields mostly do not)
    ("missing lights", {"lights": None}, "missing field lights; add a list with at least one light"),
    ("missing type", {"lights[0].type": None},
     'missing field lights[0].type; add "type": "point" or "directional"'),
    ("missing position", {"lights[0].position": None}, "missing field lights[0].position; add it as [x, y, z]"),
    ("missing intensity", {"lights[0].intensity": None}, "missing field lights[0].intensity; add it"),
    ("missing direction", {"lights[0]": {"type": "directional", "irradiance": 1}},
     "missing field lights[0].direction; add it as [x, y, z]"),
    ("missing irradiance", {"lights[0]": {"type": "directional", "direction": [0, 0, 1]}},
     "missing field lights[0].irradiance; add it"),
    # mistyped
    ("width string", {"camera.width": "64"}, 'camera.width must be an integer, got "64"'),
    ("width fraction", {"camera.width": 64.5}, "camera.width must be an integer, got 64.5"),
    ("height bool", {"camera.height": True}, "camera.height must be an integer, got true"),
    ("extent string", {"camera.extent": "1"}, 'camera.extent must be a number, got "1"'),
    ("exposure list", {"camera.exposure": [0]}, "camera.exposure must be a number, got [0]"),
    ("camera not object", {"camera": 64}, "camera must be a JSON object, got int"),
    ("center string", {"sphere.center": "origin"}, 'sphere.center must be a list of 3 finite numbers, got "origin"'),
    ("center 2d", {"sphere.center": [0, 0]}, "sphere.center must be a list of 3 finite numbers, got [0, 0]"),
    ("radius list", {"sphere.radius": [1]}, "sphere.radius must be a number, got [1]"),
    ("lights object", {"lights": {"type": "point", "position": [2, 2, 4], "intensity": 16}},
     "lights must be a list of lights, got one object; wrap it in [ ]"),
    ("lights string", {"lights": "all"}, "lights must be a non-empty list of lights; add at least one light"),
    ("light string", {"lights[0]": "point"},
     'lights[0] must be a JSON object like {"type": "point", ...}, got "point"'),
    ("type number", {"lights[0].type": 5}, 'lights[0].type must be "point" or "directional", got 5'),
    ("type unknown", {"lights[0].type": "spot"}, 'lights[0].type must be "point" or "directional", got "spot"'),
    ("position string component", {"lights[0].position": [2, "2", 4]},
     'lights[0].position must be a list of 3 finite numbers, got [2, "2", 4]'),
    ("color string", {"lights[0].color": "white"}, 'lights[0].color must be a list of 3 finite numbers, got "white"'),
    ("intensity string", {"lights[0].intensity": "bright"}, 'lights[0].intensity must be a number, got "bright"'),
    ("irradiance list", {"lights[0]": {"type": "directional", "direction": [0, 0, 1], "irradiance": []}},
     "lights[0].irradiance must be a number, got []"),
    # out of range
    ("width 0", {"camera.width": 0}, "camera.width must be > 0, got 0"),
    ("height negative", {"camera.height": -3}, "camera.height must be > 0, got -3"),
    ("width 10**400", {"camera.width": 10**400},
     "camera.width must be finite, got 1000000000000000000000000000000000000..."),
    ("extent 0", {"camera.extent": 0}, "camera.extent must be > 0, got 0"),
    ("exposure 100", {"camera.exposure": 100}, "camera.exposure must be within [-64, 64] stops, got 100"),
    ("radius negative", {"sphere.radius": -1}, "sphere.radius must be > 0, got -1"),
    ("center NaN", {"sphere.center": [float("nan"), 0, 0]},
     "sphere.center must be a list of 3 finite numbers, got [NaN, 0, 0]"),
    ("intensity negative", {"lights[0].intensity": -2}, "lights[0].intensity must be >= 0, got -2"),
    ("intensity infinite", {"lights[0].intensity": float("inf")}, "lights[0].intensity must be finite, got Infinity"),
    ("irradiance negative", {"lights[0]": {"type": "directional", "direction": [0, 0, 1], "irradiance": -1}},
     "lights[0].irradiance must be >= 0, got -1"),
    ("color negative", {"lights[0].color": [1, -1, 1]},
     "lights[0].color must have no negative component, got [1, -1, 1]"),
    ("direction zero", {"lights[0]": {"type": "directional", "direction": [0, 0, 0], "irradiance": 1}},
     "lights[0].direction must not be the zero vector"),
    ("no lights", {"lights": []}, "lights must be a non-empty list of lights; add at least one light"),
    # lights inside the sphere: at its centre, inside, on its surface
    ("light at centre", {"lights[0].position": [0, 0, 0]},
     "lights[0].position [0.0, 0.0, 0.0] is inside the sphere (distance 0 <= radius 1); move the light outside it"),
    ("light inside", {"lights[1].position": [0, 0.5, 0]},
     "lights[1].position [0.0, 0.5, 0.0] is inside the sphere (distance 0.5 <= radius 1); move the light outside it"),
    ("light on surface", {"lights[2].position": [0, 0, 1]},
     "lights[2].position [0.0, 0.0, 1.0] is inside the sphere (distance 1 <= radius 1); move the light outside it"),
    # unknown fields
    ("unknown camera field", {"camera.widht": 64},
     "camera has unknown field 'widht'; allowed: exposure, extent, height, projection, width"),
    ("unknown light field", {"lights[0].radius": 0.1},
     "lights[0] has unknown field 'radius'; allowed: axis, color, falloff, intensity, position, type"),
    ("unknown top field", {"light": []}, "scene has unknown field 'light'; allowed: camera, lights, sphere"),
]

for _name, _changes, _message in SCENE_FIELDS:
    def _make(changes):
        return lambda tmp, good: fit_scene(tmp, good, _scene(**changes))
    _fn = _make(_changes)
    _fn.__name__ = "scene_" + _name.replace(" ", "_")
    case("{tmp}/s.json: " + _message)(_fn)


def _duplicated(text_from, text_to):
    def build(tmp, good):
        text = json.dumps(default_scene(64).to_dict())
        assert text_from in text
        return fit_scene(tmp, good, text.replace(text_from, text_to, 1))
    return build


for _name, _from, _to, _field in [
    ("width", '"width": 64', '"width": 64, "width": 128', "camera.width"),
    ("intensity", '"intensity": 16.0', '"intensity": 16.0, "intensity": 1', "lights[0].intensity"),
    ("sphere", '"sphere"', '"sphere": {}, "sphere"', "sphere"),
    ("lights", '"lights"', '"lights": [], "lights"', "lights"),
]:
    _fn = _duplicated(_from, _to)
    _fn.__name__ = f"scene_duplicate_{_name}"
    case("{tmp}/s.json: field " + _field + " is given twice; keep one of them")(_fn)


@case("the sphere covers no pixel of the image; check the scene's sphere and camera")
def sphere_off_the_image(tmp, good):
    return fit_scene(tmp, good, _scene(**{"sphere.center": [9, 0, 0]}))


NOTHING_LIT = ("the scene's lights reach no visible pixel of the sphere (each is behind it or has zero "
               "power): nothing to fit; put a light on the camera's side")


@case(NOTHING_LIT)
def lights_behind_the_sphere(tmp, good):
    return fit_scene(tmp, good, _scene(**{f"lights[{i}].position": [x, y, -4.0]
                                          for i, (x, y) in enumerate([(0, 0), (0.3, 0), (0, -0.3)])}))


@case(NOTHING_LIT)
def lights_of_zero_power(tmp, good):
    return fit_scene(tmp, good, _scene(**{f"lights[{i}].intensity": 0 for i in range(3)}))


# dataset JSON files

def _dataset(tmp, good, **changes):
    """A valid one-image dataset (gold.exr, the default lights, the sphere in pixels) with
    top-level ``changes`` (None deletes); an ``images0`` change replaces images[0]."""
    (tmp / "a.exr").write_bytes((good / "gold.exr").read_bytes())
    data = {"images": [{"file": "a.exr", "lights": default_scene(64).to_dict()["lights"]}],
            "sphere": {"center_px": [32, 32], "radius_px": 32}}
    for key, value in changes.items():
        if key == "images0":
            data["images"][0] = value
        elif value is None:
            del data[key]
        else:
            data[key] = value
    return ["fit", _write(tmp / "ds.json", data), "--json", tmp / "out.json"]


LIGHTS = default_scene(64).to_dict()["lights"]
DATASET_FIELDS = [
    ("images missing", {"images": None}, 'a dataset needs "images": a non-empty list of {"file", "lights"}'),
    ("images empty", {"images": []}, 'a dataset needs "images": a non-empty list of {"file", "lights"}'),
    ("image string", {"images0": "a.exr"}, 'images[0] needs "file" (a path) and "lights"'),
    ("file missing", {"images0": {"lights": LIGHTS}}, 'images[0] needs "file" (a path) and "lights"'),
    ("file number", {"images0": {"file": 5, "lights": LIGHTS}}, 'images[0] needs "file" (a path) and "lights"'),
    ("lights missing", {"images0": {"file": "a.exr"}}, 'images[0] needs "file" (a path) and "lights"'),
    ("file absent", {"images0": {"file": "nope.exr", "lights": LIGHTS}},
     "images[0] file nope.exr does not exist; check the path"),
    ("image unknown field", {"images0": {"file": "a.exr", "lights": LIGHTS, "light": []}},
     "images[0] has unknown field 'light'; allowed: file, lights"),
    ("unknown field", {"imgs": []}, "unknown field 'imgs'; allowed: camera, encoding, images, mask, sphere"),
    ("encoding", {"encoding": "sRGB"}, 'encoding must be "srgb" or "linear", got "sRGB"'),
    ("mask number", {"mask": 5}, "mask must be the path of a mask image, got 5"),
    ("mask absent", {"mask": "m.png"}, "mask m.png does not exist; check the path"),
    ("sphere string", {"sphere": "middle"},
     "sphere must be an object with center_px and radius_px (or center and radius)"),
    ("center_px string", {"sphere": {"center_px": "12", "radius_px": 30}},
     'sphere.center_px must be [x, y], two finite numbers of pixels, got "12"'),
    ("center_px 3d", {"sphere": {"center_px": [1, 2, 3], "radius_px": 30}},
     "sphere.center_px must be [x, y], two finite numbers of pixels, got [1, 2, 3]"),
    ("radius_px missing", {"sphere": {"center_px": [32, 32]}},
     "missing field sphere.radius_px; add the sphere's radius in pixels"),
    ("radius_px string", {"sphere": {"center_px": [32, 32], "radius_px": "30"}},
     'sphere.radius_px must be a finite number of pixels, got "30"'),
    ("radius_px 0", {"sphere": {"center_px": [32, 32], "radius_px": 0}}, "sphere.radius_px must be > 0, got 0"),
    ("sphere unknown field", {"sphere": {"center_px": [32, 32], "radius_px": 30, "radius": 1}},
     "sphere has unknown field 'radius' beside center_px; allowed: center_px, radius_px"),
    ("camera size", {"sphere": {"center": [0, 0, 0], "radius": 1}, "camera": {"width": 64}},
     "camera may not hold width or height (its size is the images' size)"),
    ("light intensity", {"images0": {"file": "a.exr", "lights": [{**LIGHTS[0], "intensity": -1}]}},
     "images[0]: lights[0].intensity must be >= 0, got -1"),
    ("lights behind", {"images0": {"file": "a.exr", "lights": [{**LIGHTS[0], "position": [0, 0, -4]}]}},
     "no light of a.exr reaches a visible pixel of the sphere (each is behind it or has zero power): "
     "nothing to fit; fix its lights or leave the image out"),
    ("lights of zero power", {"images0": {"file": "a.exr", "lights": [{**l, "intensity": 0} for l in LIGHTS]}},
     "no light of a.exr reaches a visible pixel of the sphere (each is behind it or has zero power): "
     "nothing to fit; fix its lights or leave the image out"),
]

for _name, _changes, _message in DATASET_FIELDS:
    def _make(changes):
        return lambda tmp, good: _dataset(tmp, good, **changes)
    _fn = _make(_changes)
    _fn.__name__ = "dataset_" + _name.replace(" ", "_")
    case("{tmp}/ds.json: " + _message)(_fn)


@case("{tmp}/ds.json: field images[0].file is given twice; keep one of them")
def dataset_duplicate_file(tmp, good):
    argv = _dataset(tmp, good)
    text = (tmp / "ds.json").read_text().replace('"file": "a.exr"', '"file": "a.exr", "file": "b.exr"')
    (tmp / "ds.json").write_text(text)
    return argv


@case("dataset file {tmp}/ds.json is not valid JSON (line 1: Expecting value); fix the syntax")
def dataset_invalid_json(tmp, good):
    return ["fit", _write(tmp / "ds.json", "[")]


@case("{tmp}/empty has no filenames.txt: not a DiLiGenT folder; add filenames.txt (one image per line) "
      "or pass a dataset JSON")
def dataset_empty_folder(tmp, good):
    (tmp / "empty").mkdir()
    return ["fit", tmp / "empty"]



@case("{tmp}/ball has numbered images (gray.0.exr, ...) but no gray.mask.exr beside them (the CSE 455 layout); "
      "add the sphere's mask as gray.mask.exr (white on the sphere), or list the images in filenames.txt "
      "(DiLiGenT), or pass a dataset JSON")
def cse455_folder_without_its_mask(tmp, good):
    (tmp / "ball").mkdir()
    for i in range(2):
        (tmp / "ball" / f"gray.{i}.exr").write_bytes((good / "gold.exr").read_bytes())
    (tmp / "ball" / "lights.txt").write_text("2\n0 0 1\n0.5 0.5 0.7\n")
    return ["fit", tmp / "ball"]


def _cse455(tmp, good, numbers, lights):
    """A CSE 455 folder: gold.exr as gray.N.exr for each of ``numbers``, its mask, and ``lights``
    as lights.txt."""
    (tmp / "ball").mkdir()
    for i in numbers:
        (tmp / "ball" / f"gray.{i}.exr").write_bytes((good / "gold.exr").read_bytes())
    write_image(tmp / "ball" / "gray.mask.exr", np.ones((64, 64, 3), np.float32))
    (tmp / "ball" / "lights.txt").write_text(lights)
    return ["fit", tmp / "ball"]


@case("{tmp}/ball: gray.1.exr is missing: the images are numbered 0 to 2 and take the directions of lights.txt in "
      "that order, so the later ones would take the wrong lights; add it, or renumber the images from 0 without a "
      "gap and remove its direction from lights.txt")
def cse455_gap_in_the_numbering(tmp, good):
    return _cse455(tmp, good, (0, 2), "2\n0 0 1\n0.5 0.5 0.7\n")


@case("{tmp}/ball: gray.1.exr is missing, but gray.1.png is there: the images are read with the mask's extension "
      "(gray.mask.exr); save it as gray.1.exr like the others")
def cse455_one_image_of_another_extension(tmp, good):
    argv = _cse455(tmp, good, (0, 2), "3\n0 0 1\n0.5 0.5 0.7\n0.3 0.2 0.9\n")
    write_image(tmp / "ball" / "gray.1.png", np.full((64, 64, 3), 0.2, np.float32))
    return argv


@case("{tmp}/ball: gray.01.exr and gray.1.exr are both image number 1; keep one of them")
def cse455_two_images_of_one_number(tmp, good):
    argv = _cse455(tmp, good, (0, 1), "2\n0 0 1\n0.5 0.5 0.7\n")
    (tmp / "ball" / "gray.01.exr").write_bytes((good / "gold.exr").read_bytes())
    return argv


@case("{tmp}/ball/lights.txt, line 1: the count says 3 lights but 2 directions follow it; give one direction per "
      "image and their count on the first line")
def cse455_count_not_the_directions(tmp, good):
    return _cse455(tmp, good, (0, 1), "3\n0 0 1\n0.5 0.5 0.7\n")


@case("{tmp}/ball: 2 light directions in {tmp}/ball/lights.txt for 3 images (numbered 0 to 2); give one direction "
      "per image, in the order of their numbers, and their count on the first line")
def cse455_count_not_the_images(tmp, good):
    return _cse455(tmp, good, (0, 1, 2), "2\n0 0 1\n0.5 0.5 0.7\n")


@case("{tmp}/ball/lights.txt, line 3 (gray.1.exr): the light points straight away from the camera (z = -1 in camera "
      "coordinates: x right, y up, z towards the camera) and lights no visible point of the sphere; check the sign "
      "of z, or leave the image out")
def cse455_light_straight_away(tmp, good):
    return _cse455(tmp, good, (0, 1), "2\n0 0 1\n0 0 -2\n")


@case("{tmp}/ball: image b.exr is 48x40 but a.exr is 64x64; all images must be the same size: crop or scale it to "
      "match, or leave it out")
def diligent_images_of_two_sizes(tmp, good):
    (tmp / "ball").mkdir()
    (tmp / "ball" / "a.exr").write_bytes((good / "gold.exr").read_bytes())
    write_image(tmp / "ball" / "b.exr", np.full((40, 48, 3), 0.5, np.float32))
    (tmp / "ball" / "filenames.txt").write_text("a.exr\nb.exr\n")
    (tmp / "ball" / "light_directions.txt").write_text("0 0 1\n0.5 0.5 0.7\n")
    return ["fit", tmp / "ball"]


@case("{tmp}/ball has no filenames.txt (not a DiLiGenT folder) but holds dataset.json; pass {tmp}/ball/dataset.json "
      "(the dataset JSON) instead of the folder")
def folder_of_a_dataset_json(tmp, good):
    (tmp / "ball").mkdir()
    _dataset(tmp / "ball", good)
    os.rename(tmp / "ball" / "ds.json", tmp / "ball" / "dataset.json")
    return ["fit", tmp / "ball"]

# workflow, geometry, material

@case("unknown model 'foo'; choose one of metallic, specular or auto (datasets: the better of both on "
      "held-out images)")
def unknown_model(tmp, good):
    return fit_image(tmp, good, good / "gold.exr", "--model", "foo")


@case("unknown geometry 'beckmann'; choose one of schlick-ggx, smith-ggx")
def unknown_geometry(tmp, good):
    return fit_image(tmp, good, good / "gold.exr", "--geometry", "beckmann")


@case("unknown material 'unobtainium'; choose one of water, plastic_low, plastic_high, glass_high, "
      "diamond, iron, copper, gold, aluminium, silver")
def unknown_material(tmp, good):
    return ["render", "--material", "unobtainium", "-o", tmp / "out.exr"]


@case("roughness must be in [0, 1], got 2")
def roughness_out_of_range(tmp, good):
    return ["render", "--material", "gold", "--roughness", "2", "-o", tmp / "out.exr"]


@case("albedo must be 3 numbers in [0, 1], got [2.0, 0.0, 0.0]")
def albedo_out_of_range(tmp, good):
    return ["render", "--albedo", "2,0,0", "-o", tmp / "out.exr"]


# outputs

@case("{tmp}/out.json already exists; pass --force to overwrite it (force=True from Python)")
def existing_json(tmp, good):
    (tmp / "out.json").write_bytes(b'{"keep": "me"}\n')
    return fit_image(tmp, good, good / "gold.exr")


@case("{tmp}/out.exr already exists; pass --force to overwrite it (force=True from Python)")
def existing_render(tmp, good):
    (tmp / "out.exr").write_bytes((good / "gold.exr").read_bytes()[::-1])
    return ["render", "--material", "gold", "--scene", good / "scene.json", "-o", tmp / "out.exr"]


# numbers that only a dataset or several inputs read: refused on one image too, not ignored

@case("--edge must be in (0, 1] (a fraction of the sphere's radius), got nan")
def edge_nan_on_one_image(tmp, good):
    return fit_image(tmp, good, good / "gold.exr", "--edge", "nan")


@case("--max-samples must be at least 1000, got -3")
def max_samples_negative_on_one_image(tmp, good):
    return fit_image(tmp, good, good / "gold.exr", "--max-samples", "-3")


@case("--batch must be at least 1, got 0")
def batch_zero_on_one_image(tmp, good):
    return fit_image(tmp, good, good / "gold.exr", "--batch", "0")


@case("--seed must be a whole number >= 0, got -1")
def fit_seed_negative(tmp, good):
    return fit_image(tmp, good, good / "gold.exr", "--seed", "-1")


@case("--json {tmp}/gold.exr is an input of this command; write the output to another file")
def json_onto_its_image_even_with_force(tmp, good):
    (tmp / "gold.exr").write_bytes((good / "gold.exr").read_bytes())
    return ["fit", tmp / "gold.exr", "--scene", good / "scene.json", "--json", tmp / "gold.exr", "--force"]


@case("--output {tmp}/scene.json is an input of this command; write the output to another file")
def render_onto_its_scene_even_with_force(tmp, good):
    (tmp / "scene.json").write_bytes((good / "scene.json").read_bytes())
    return ["render", "--material", "gold", "--scene", tmp / "scene.json", "-o", tmp / "scene.json", "--force"]


@case("--jsonl {tmp}/b.exr is an input of this command; write the output to another file")
def jsonl_onto_an_image_even_with_force(tmp, good):
    for name in ("a.exr", "b.exr"):
        (tmp / name).write_bytes((good / "gold.exr").read_bytes())
    return ["fit", tmp / "a.exr", tmp / "b.exr", "--scene", good / "scene.json", "--jsonl", tmp / "b.exr", "--force"]


@case("--json {tmp}/a.exr is an input of this command; write the output to another file")
def json_onto_a_datasets_image_even_with_force(tmp, good):
    return [*_dataset(tmp, good)[:2], "--json", tmp / "a.exr", "--force"]


@case("--maps {tmp} holds an input of this command ({tmp}/ds.json); replacing it would delete it: write the maps "
      "to another folder")
def maps_onto_the_datasets_folder_even_with_force(tmp, good):
    return [*_dataset(tmp, good)[:2], "--maps", tmp, "--force"]


@case("cannot write {tmp}/no/out.json: folder {tmp}/no does not exist; create it first")
def output_folder_missing(tmp, good):
    return ["fit", good / "gold.exr", "--scene", good / "scene.json", "--json", tmp / "no" / "out.json"]


@case("cannot write {tmp}/notes.txt/out.json: {tmp}/notes.txt is a file, not a folder; choose another path")
def output_under_a_file(tmp, good):
    (tmp / "notes.txt").write_text("not a folder\n")
    return ["fit", good / "gold.exr", "--scene", good / "scene.json", "--json", tmp / "notes.txt" / "out.json"]


@case("cannot write {tmp}/results: it is a folder; give a file name")
def output_is_a_folder(tmp, good):
    (tmp / "results").mkdir()
    return ["fit", good / "gold.exr", "--scene", good / "scene.json", "--json", tmp / "results", "--force"]


@case(re.compile(r"cannot write /sys/pbrfit-catalogue\.json: folder /sys is not writable \((Permission denied|"
                 r"Read-only file system)\); choose a folder you can write to"))
def output_folder_not_writable(tmp, good):
    if not os.path.isdir("/sys") or _can_create_in("/sys"):
        pytest.skip("needs a folder no one can create files in (/sys on Linux)")
    return ["fit", good / "gold.exr", "--scene", good / "scene.json", "--json", "/sys/pbrfit-catalogue.json"]


def _can_create_in(folder):
    import tempfile
    try:
        tempfile.TemporaryFile(dir=folder).close()
        return True
    except OSError:
        return False


@case("cannot write {tmp}/out.jpg: unsupported extension .jpg; use .exr, .hdr, .png or .tif")
def render_unsupported_extension(tmp, good):
    return ["render", "--material", "gold", "--scene", good / "scene.json", "-o", tmp / "out.jpg"]


# normal maps and per-pixel maps

@case("normal map {tmp}/n.exr does not exist; check the path")
def missing_normal_map(tmp, good):
    return fit_image(tmp, good, good / "gold.exr", "--normals", tmp / "n.exr")


@case("normal map {tmp}/n.exr is 32x32 but the images are 64x64; use a normal map of the images' size")
def normal_map_of_another_size(tmp, good):
    write_image(tmp / "n.exr", np.tile(np.float32([0, 0, 1]), (32, 32, 1)))
    return fit_image(tmp, good, good / "gold.exr", "--normals", tmp / "n.exr")


@case("{tmp}/n.exr holds mostly no unit normals (its values lie in [0, 1]: an encoded n * 0.5 + 0.5 map stored "
      "as float; store it as an 8/16-bit PNG or decode it); write unit vectors (x right, y up, z towards the camera)")
def encoded_normal_map_stored_as_float(tmp, good):
    write_image(tmp / "n.exr", np.tile(np.float32([0.5, 0.5, 1.0]), (64, 64, 1)))
    return fit_image(tmp, good, good / "gold.exr", "--normals", tmp / "n.exr")


@case("{tmp}/n.exr holds no normals: every pixel is zero; write the unit normals (x right, y up, z towards the "
      "camera), zero only off the object")
def normal_map_of_zeros(tmp, good):       # said "every normal faces away from the camera (z <= 0)... flip z"
    write_image(tmp / "n.exr", np.zeros((64, 64, 3), np.float32))
    return fit_image(tmp, good, good / "gold.exr", "--normals", tmp / "n.exr")


@case("{tmp}/n.png records that it is sRGB-encoded, and its codes are unit normals only decoded from sRGB; a normal "
      "map is data, not colour: write its n * 0.5 + 0.5 codes linear (no sRGB transfer)")
def normal_map_png_written_srgb(tmp, good):     # warned "read as linear, as asked" (none was), then "mostly no unit"
    from pbrfit.maps.objects import bumps
    nm = bumps(64)
    write_image(tmp / "n.png", np.where(nm.valid[..., None], nm.normal * 0.5 + 0.5, 0.0), bits=8, encoding="srgb")
    return fit_image(tmp, good, good / "gold.exr", "--normals", tmp / "n.png")


@case("--depth places the surface of a normal map; pass --normals FILE too")
def depth_without_normals(tmp, good):
    return fit_image(tmp, good, good / "gold.exr", "--depth", good / "gold.exr")


@case("--maps fits every pixel from many images under different lights; pass a dataset (a folder or a dataset "
      "JSON)")
def maps_of_one_image(tmp, good):
    return fit_image(tmp, good, good / "gold.exr", "--maps", tmp / "maps")


# the command line's own arguments (argparse's refusals, in pbrfit's one line)

@case("argument --albedo: expected r,g,b (three numbers), got '0.8,0.2'; see pbrfit render --help")
def albedo_of_two_numbers(tmp, good):
    return ["render", "--albedo", "0.8,0.2", "-o", tmp / "out.png"]


@case("the following arguments are required: -o/--output; see pbrfit render --help")
def render_without_output(tmp, good):
    return ["render", "--material", "gold"]


def _params():
    for name, (fn, message, xfail) in CASES.items():
        marks = [pytest.mark.xfail(strict=True, reason=xfail)] if xfail else []
        yield pytest.param(name, id=name, marks=marks)


def _fill(text, tmp, good, escape=lambda x: x):
    return text.replace("{tmp}", escape(str(tmp))).replace("{good}", escape(str(good)))


def _snapshot(folder):
    return {p.relative_to(folder): p.read_bytes() for p in sorted(Path(folder).rglob("*")) if p.is_file()}


@pytest.mark.parametrize("name", list(_params()))
def test_catalogue(name, tmp_path, good, capsys):
    fn, message, _ = CASES[name]
    argv = [str(a) for a in fn(tmp_path, good)]
    before, good_before = _snapshot(tmp_path), _snapshot(good)
    try:
        code = main(argv)
    except SystemExit as e:   # argparse
        code = e.code
    out, err = capsys.readouterr()
    if isinstance(message, re.Pattern):
        pattern = _fill(message.pattern, tmp_path, good, re.escape)
        assert re.fullmatch(r"pbrfit: error: " + pattern + r"\n", err), err
    else:
        assert err == "pbrfit: error: " + _fill(message, tmp_path, good) + "\n"
    assert code == 2 and out == ""
    # nothing written: no new file, no temporary, existing files byte-identical
    assert _snapshot(tmp_path) == before
    assert _snapshot(good) == good_before


@pytest.mark.parametrize("name", ["png_bytes_named_exr", "scene_duplicate_width"])
def test_catalogue_through_a_real_process(name, tmp_path, good):
    """The console entry point prints the same one line, and C libraries print nothing."""
    fn, message, _ = CASES[name]
    argv = [str(a) for a in fn(tmp_path, good)]
    proc = subprocess.run([sys.executable, "-m", "pbrfit.cli", *argv], capture_output=True, text=True)
    assert proc.returncode == 2
    assert proc.stderr == "pbrfit: error: " + _fill(message, tmp_path, good) + "\n"
    assert "Traceback" not in proc.stderr and proc.stdout == ""


# --- inputs that look odd but are valid --------------------------------------------------------

@pytest.mark.parametrize("channels", [1, 2, 4])
def test_channels_are_accepted(tmp_path, good, capsys, channels):
    """Grey is broadcast to RGB; grey + alpha and RGBA ignore alpha, which marks nothing clipped
    even when it is opaque (the maximum code value); the fit of each finds the render's roughness."""
    inp = oiio.ImageInput.open(str(good / "gold.png"))          # its codes as they are; dim: nothing clipped
    codes = np.asarray(inp.read_image(0, 0, 0, 3, oiio.UINT16))
    inp.close()
    opaque = np.full(codes.shape[:2] + (1,), 65535, np.uint16)
    data = {1: codes[..., 1:2], 2: np.concatenate([codes[..., 1:2], opaque], -1),
            4: np.concatenate([codes, opaque], -1)}[channels]
    path = _raw_image(tmp_path / f"c{channels}.png", data, oiio.UINT16)
    image = read_image(path)
    expected = read_image(good / "gold.png").pixels
    if channels < 3:
        assert np.array_equal(image.pixels, np.repeat(expected[..., 1:2], 3, -1))
    else:
        assert np.array_equal(image.pixels, expected)
    assert not image.clipped.any()
    assert main(["fit", str(path), "--scene", str(good / "scene.json")]) == 0
    out, err = capsys.readouterr()
    assert "pixels fitted (0 clipped: their clipped channels left out)" in out and "error" not in err
    # the render's roughness, from every channel count (noise-free 16-bit codes: to 1e-3)
    assert abs(float(re.search(r"roughness +([0-9.]+)", out).group(1)) - GOLD.roughness) < 1e-3, out


def test_light_at_the_camera(good):
    """The camera is orthographic, at z = +infinity: lights on the view axis (a directional
    light along +z, a distant point light) are valid and light every visible pixel."""
    from pbrfit import Scene
    from pbrfit.geometry import pixel_geometry

    scene = Scene.from_dict(_scene(lights=[{"type": "directional", "direction": [0, 0, 1], "irradiance": 2},
                                           {"type": "point", "position": [0, 0, 1e4], "intensity": 2e8}]))
    image = render(GOLD, scene)
    geom = pixel_geometry(scene)
    assert np.all(np.isfinite(image))
    inner = geom.mask & (geom.normal[..., 2] > 1e-3)
    assert np.all(image[inner].max(-1) > 0)


@pytest.mark.parametrize("where", ["background", "masked"])
def test_nan_pixels_outside_the_fit_are_ignored(tmp_path, good, capsys, where):
    pixels = read_image(good / "gold.exr").pixels.copy()
    mask = np.ones((64, 64))
    if where == "background":
        pixels[0, 0] = np.nan      # a corner: off the sphere
    else:
        pixels[32, 32] = np.nan    # on the sphere, but masked out
        mask[30:35, 30:35] = 0
    write_image(tmp_path / "nan.exr", pixels)
    write_image(tmp_path / "mask.png", mask, encoding="linear", bits=8)
    assert main(["fit", str(tmp_path / "nan.exr"), "--scene", str(good / "scene.json"),
                 "--mask", str(tmp_path / "mask.png")]) == 0
    assert capsys.readouterr().err == ""
