"""Fuzzing the parsers: no input makes them fail with anything but a one-line InputError.

The budget is small for CI; raise it with PBRFIT_FUZZ_EXAMPLES=2000 for a longer run.
"""

import json
import os

import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from pbrfit import InputError, Scene, read_image
from pbrfit.dataset import load_dataset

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


@FUZZ
@given(st.binary(max_size=400), st.sampled_from([".png", ".exr", ".tif", ".hdr", ".tga"]))
def test_image_reader_never_crashes(tmp_path, data, ext):
    path = tmp_path / f"fuzz{ext}"
    path.write_bytes(data)
    _only_input_errors(read_image, path)


@FUZZ
@given(st.one_of(json_values, st.dictionaries(st.sampled_from(["images", "mask", "sphere", "camera",
                                                                 "encoding"]), json_values, max_size=4)))
def test_dataset_parser_never_crashes(tmp_path, data):
    path = tmp_path / "ds.json"
    path.write_text(json.dumps(data))
    _only_input_errors(load_dataset, path)
