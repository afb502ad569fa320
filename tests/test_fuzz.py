"""Fuzzing the parsers: no input makes them fail with anything but a one-line InputError.

The budget is small for CI; raise it with PBRFIT_FUZZ_EXAMPLES=2000 for a longer run.
"""

import json
import os

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from pbrfit import InputError, Scene, read_image, write_image
from pbrfit.photos import load_dataset

EXAMPLES = int(os.environ.get("PBRFIT_FUZZ_EXAMPLES", "150"))
FUZZ = settings(max_examples=EXAMPLES, deadline=None,
                suppress_health_check=[HealthCheck.function_scoped_fixture, HealthCheck.too_slow])

scalars = st.one_of(st.none(), st.booleans(), st.integers(-10**6, 10**6),
                    st.floats(allow_nan=True, allow_infinity=True), st.text(max_size=8))
json_values = st.recursive(scalars, lambda inner: st.one_of(
    st.lists(inner, max_size=5), st.dictionaries(st.text(max_size=10), inner, max_size=5)), max_leaves=20)
keys = st.sampled_from(["camera", "sphere", "lights", "width", "height", "extent", "exposure",
                        "center", "radius", "type", "position", "intensity", "direction",
                        "irradiance", "color", "point", "directional"])
scene_like = st.recursive(scalars, lambda inner: st.one_of(
    st.lists(inner, max_size=4), st.dictionaries(keys, inner, max_size=6)), max_leaves=30)


def _only_input_errors(fn, *args):
    try:
        return fn(*args)
    except InputError as e:
        assert str(e) and "\n" not in str(e)
        return None


@FUZZ
@given(st.one_of(json_values, scene_like))
def test_scene_parser_never_crashes(data):
    scene = _only_input_errors(Scene.from_dict, data)
    if scene is not None:   # what it accepts is a usable scene
        assert scene.camera.width > 0 and scene.sphere.radius > 0 and scene.lights


IMAGE_EXTS = [".png", ".exr", ".tif", ".tiff", ".hdr", ".tga", ".jpg", ".bmp", ".ppm"]
#: Real file signatures, so that random bytes after them reach the decoders themselves.
SIGNATURES = [b"", b"\x89PNG\r\n\x1a\n", b"\x76\x2f\x31\x01", b"II*\x00", b"MM\x00*",
              b"#?RADIANCE\n", b"\xff\xd8\xff", b"BM", b"P6\n"]


def _read_or_input_error(path):
    image = _only_input_errors(read_image, path)
    if image is not None:   # what it accepts is a usable image
        assert image.pixels.dtype == np.float32 and image.pixels.ndim == 3 and image.pixels.shape[-1] == 3
        assert image.clipped.shape == image.pixels.shape[:2]


@FUZZ
@given(st.sampled_from(SIGNATURES), st.binary(max_size=400), st.sampled_from(IMAGE_EXTS))
def test_image_reader_never_crashes(tmp_path, signature, data, ext):
    path = tmp_path / f"fuzz{ext}"
    path.write_bytes(signature + data)
    _read_or_input_error(path)


@pytest.fixture(scope="module")
def real_images(tmp_path_factory):
    """Small real files of every format pbrfit writes: {extension: bytes}."""
    folder = tmp_path_factory.mktemp("real")
    rng = np.random.default_rng(0)
    pixels = rng.uniform(0, 1.2, (12, 10, 3)).astype(np.float32)
    files = {}
    for name, kwargs in [("a.exr", {}), ("a.hdr", {}), ("a.png", {}), ("b.png", {"bits": 8}),
                         ("a.tif", {}), ("f.tif", {"bits": 32})]:
        write_image(folder / name, pixels, **kwargs)
        files[name] = (folder / name).read_bytes()
    return files


@FUZZ
@given(st.data())
def test_image_reader_on_damaged_real_files(tmp_path, real_images, data):
    """Real files cut short or with bytes overwritten (headers, chunk sizes, compressed data)."""
    name = data.draw(st.sampled_from(sorted(real_images)))
    raw = bytearray(real_images[name])
    raw = raw[:data.draw(st.integers(1, len(raw)))]
    for _ in range(data.draw(st.integers(0, 6))):
        raw[data.draw(st.integers(0, len(raw) - 1))] = data.draw(st.integers(0, 255))
    path = tmp_path / f"damaged{os.path.splitext(name)[1]}"
    path.write_bytes(bytes(raw))
    _read_or_input_error(path)


@FUZZ
@given(st.one_of(json_values, st.dictionaries(st.sampled_from(["images", "mask", "sphere", "camera",
                                                                 "encoding"]), json_values, max_size=4)))
def test_dataset_parser_never_crashes(tmp_path, data):
    path = tmp_path / "ds.json"
    path.write_text(json.dumps(data))
    _only_input_errors(load_dataset, path)
