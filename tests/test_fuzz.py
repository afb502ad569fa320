"""Fuzzing the parsers: no input makes them fail with anything but a one-line InputError.

The budget is small for CI; raise it with PBRFIT_FUZZ_EXAMPLES=2000 for a longer run.
"""

import json
import os
from pathlib import Path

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


# --- the DiLiGenT text files, the CLI's numbers and the API's arguments ----------------------

@pytest.fixture(scope="module")
def diligent(tmp_path_factory):
    """A valid DiLiGenT folder of 4 images (32x32): {file name: text} of its three text files."""
    from pbrfit.synthetic import simulate_photos
    folder = tmp_path_factory.mktemp("fuzz") / "ball"
    simulate_photos(folder, n_lights=4, size=32, radius_px=12)
    return folder


tokens = st.one_of(st.floats(allow_nan=True, allow_infinity=True).map(repr), st.integers(-10**30, 10**30).map(str),
                   st.sampled_from(["nan", "inf", "-inf", "1e400", "-0", "x", "0x10", "1_000", "#", ",", "\t"]),
                   st.text(max_size=4))
text_lines = st.lists(st.lists(tokens, max_size=7).map(" ".join), max_size=8).map("\n".join)


@FUZZ
@given(st.sampled_from(["filenames.txt", "light_directions.txt", "light_intensities.txt"]), text_lines)
def test_diligent_text_files_never_crash(tmp_path, diligent, name, text):
    import shutil
    import tempfile
    # a fresh copy for each example (tmp_path is shared by all of them): one text file changed
    folder = shutil.copytree(diligent, Path(tempfile.mkdtemp(dir=tmp_path)) / "ball")
    (folder / name).write_text(text)
    dataset = _only_input_errors(load_dataset, folder)
    if dataset is not None:   # what it accepts: unit directions, finite images
        for view in dataset.views:
            d = np.asarray(view.lights[0].direction)
            assert np.isclose(np.linalg.norm(d), 1.0) and np.isfinite(view.image.pixels).all()


numbers = st.one_of(tokens, st.lists(tokens, min_size=1, max_size=4).map(",".join))
#: (command line before the flag, the flag): every flag that takes a number, on a 16x16 scene
NUMBER_FLAGS = [(["render", "--albedo", "0.5,0.5,0.5", "--metallic", "0"], flag)
                for flag in ("--roughness", "--albedo", "--metallic", "--noise", "--seed", "--bits")] + \
               [(["render", "--f0", "0.04,0.04,0.04", "--diffuse", "0.5,0.5,0.5"], flag)
                for flag in ("--f0", "--diffuse")] + \
               [(["convert"], flag) for flag in ("--roughness", "--alpha", "--srgb", "--linear", "--f0", "--ior")] + \
               [(["fit", "IMAGE"], flag) for flag in ("--holdout", "--seed", "--max-samples", "--edge", "--batch",
                                                      "--max-steps")]


@pytest.fixture(scope="module")
def small(tmp_path_factory):
    """A 16x16 scene file and an EXR of gold under it."""
    from pbrfit import Material, default_scene, render
    d = tmp_path_factory.mktemp("small")
    scene = default_scene(16)
    (d / "s.json").write_text(json.dumps(scene.to_dict()))
    write_image(d / "g.exr", render(Material.from_table("gold", 0.4), scene))
    return d


@settings(max_examples=max(EXAMPLES // 2, 20), deadline=None,
          suppress_health_check=[HealthCheck.function_scoped_fixture, HealthCheck.too_slow])
@given(st.sampled_from(NUMBER_FLAGS), numbers)
def test_every_number_flag_gives_a_result_or_one_line(tmp_path, small, capsys, command, value):
    from pbrfit.cli import main
    head, flag = command
    out = tmp_path / "out.png"
    out.unlink(missing_ok=True)
    argv = [str(small / "g.exr") if a == "IMAGE" else a for a in head] + [flag, value]
    argv += {"render": ["--scene", str(small / "s.json"), "-o", str(out)],
             "fit": ["--scene", str(small / "s.json")], "convert": []}[head[0]]
    try:
        code = main(argv)
    except SystemExit as e:            # argparse's usage errors
        code = e.code
    captured = capsys.readouterr()
    assert "Traceback" not in captured.err and "internal error" not in captured.err, (argv, captured.err)
    assert code in (0, 2, 3), (argv, code, captured.err)
    if code == 2:               # one line, whether pbrfit or argparse refused the value
        lines = captured.err.strip().splitlines()
        assert len(lines) == 1 and lines[0].startswith("pbrfit: error: "), (argv, captured.err)
    if code == 0 and head[0] == "render":
        assert np.isfinite(read_image(out).pixels).all()


junk = st.one_of(scalars, st.lists(scalars, max_size=4), st.sampled_from(["float16", "huber2", "srgb", -1, 0, 1e9]))


@settings(max_examples=max(EXAMPLES // 3, 20), deadline=None,
          suppress_health_check=[HealthCheck.function_scoped_fixture, HealthCheck.too_slow])
@given(st.sampled_from(["model", "geometry", "scale", "loss", "max_steps", "rtol", "atol", "dtype", "mask"]), junk)
def test_fit_arguments_never_crash(small, name, value):
    from pbrfit import default_scene, fit
    image = read_image(small / "g.exr")
    result = _only_input_errors(lambda: fit(image, default_scene(16), **{name: value}))
    if result is not None:     # accepted: a finite material
        assert np.isfinite(result.material.f0).all() and 0 <= result.material.roughness <= 1


@FUZZ
@given(st.sampled_from(["metallic_workflow", "specular_workflow", "from_table"]), junk, junk, junk)
def test_material_constructors_never_crash(kind, a, b, c):
    from pbrfit import Material
    args = (a, c) if kind == "from_table" else (a, b, c)
    material = _only_input_errors(getattr(Material, kind), *args)
    if material is not None:
        assert all(0 <= v <= 1 for v in (*material.f0, *material.diffuse, material.roughness))


def _dataset_fields(small):
    from pbrfit import default_scene
    return {"images": [{"file": str(small / "g.exr"), "lights": default_scene(16).to_dict()["lights"]}] * 2,
            "sphere": {"center_px": [8, 8], "radius_px": 8}, "encoding": "linear", "camera": {"exposure": 0}}


def _paths(value, prefix=()):
    """Every path into a JSON value, as tuples of keys and indices."""
    yield prefix
    items = value.items() if isinstance(value, dict) else enumerate(value) if isinstance(value, list) else ()
    for key, inner in items:
        yield from _paths(inner, (*prefix, key))


@FUZZ
@given(st.data())
def test_dataset_json_with_one_field_changed_never_crashes(tmp_path, small, data):
    """A valid dataset with one value anywhere in it replaced (or deleted): deeper than random JSON reaches."""
    doc = _dataset_fields(small)
    path = data.draw(st.sampled_from(list(_paths(doc))[1:]))
    target = _copy_along(doc, path)
    if data.draw(st.booleans()) and isinstance(target, dict):
        del target[path[-1]]
    else:
        target[path[-1]] = data.draw(json_values)
    file = tmp_path / "ds.json"
    file.write_text(json.dumps(doc))
    dataset = _only_input_errors(load_dataset, file)
    if dataset is not None:
        assert dataset.views and all(np.isfinite(v.image.pixels).all() for v in dataset.views)


def _copy_along(doc, path):
    """The container at ``path[:-1]`` in ``doc``, each container on the way copied (the images
    list repeats one dict), so that a change lands in one place only."""
    target = doc
    for key in path[:-1]:
        target[key] = json.loads(json.dumps(target[key]))
        target = target[key]
    return target
