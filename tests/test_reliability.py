"""What used to pass as success or fail as an internal error: values that overflow float32,
directions that underflow, NaN written to integer images, black renders (issue: reliability)."""

import json
import re

import numpy as np
import pytest

from pbrfit import InputError, Light, Material, Scene, default_scene, read_image, render, write_image
from pbrfit.cli import main


def _scene_file(tmp_path, lights):
    path = tmp_path / "scene.json"
    path.write_text(json.dumps({**default_scene(32).to_dict(), "lights": lights}))
    return str(path)


def _render(tmp_path, capsys, lights):
    out = tmp_path / "out.exr"
    code = main(["render", "--material", "gold", "--scene", _scene_file(tmp_path, lights), "-o", str(out)])
    return code, capsys.readouterr().err, out


@pytest.mark.parametrize("light, field", [
    ({"type": "point", "position": [2, 2, 4], "intensity": 1e39}, "lights[0].intensity is 1e+39"),
    ({"type": "point", "position": [1e200, 0, 4], "intensity": 1}, "lights[0].position has a component beyond"),
    ({"type": "directional", "direction": [0, 0, 1], "irradiance": 1e300}, "lights[0].irradiance is 1e+300"),
])
def test_values_that_overflow_float32_are_refused_by_name(tmp_path, capsys, light, field):
    code, err, out = _render(tmp_path, capsys, [light])
    assert code == 2 and field in err and "float32" in err and err.count("\n") == 1
    assert not out.exists()


def test_a_direction_whose_norm_underflows_still_renders(tmp_path, capsys):
    code, err, out = _render(tmp_path, capsys, [{"type": "directional", "direction": [1e-200, 1e-200, 1e-200],
                                                 "irradiance": 3.0}])
    assert code == 0 and out.exists()
    # the direction (1, 1, 1) itself: the same light, rendered by the same programs (float32
    # rounding of its normalised direction: 1e-6 of the brightest pixel)
    same = tmp_path / "same"
    same.mkdir()
    code, _, want = _render(same, capsys, [{"type": "directional", "direction": [1, 1, 1], "irradiance": 3.0}])
    pixels, expected = read_image(out).pixels, read_image(want).pixels
    assert code == 0 and expected.max() > 0
    assert np.allclose(pixels, expected, rtol=0, atol=1e-6 * expected.max())



@pytest.mark.parametrize("light", [dict(type="directional", direction=(0, 0, 0), irradiance=1.0),
                                   dict(type="point", position=(2, 2, 4), intensity=1.0, axis=(0.0, 0.0, 0.0))],
                         ids=["direction", "led axis"])
def test_a_zero_direction_is_refused_from_python_as_from_a_scene_file(tmp_path, capsys, light):
    """A light's zero direction (or an LED's zero axis) points nowhere: Light refuses it, as
    Scene.from_dict does, instead of a render that is silently black."""
    name = "direction" if "direction" in light else "axis"
    with pytest.raises(InputError, match=f"a light's {name} must not be the zero vector"):
        Light(**light)
    code, err, out = _render(tmp_path, capsys, [{k: list(v) if isinstance(v, tuple) else v for k, v in light.items()}])
    assert code == 2 and f"lights[0].{name} must not be the zero vector" in err and not out.exists()

def test_a_render_no_light_reaches_warns(tmp_path, capsys):
    code, err, out = _render(tmp_path, capsys, [{"type": "directional", "direction": [0, 0, -1], "irradiance": 3}])
    assert code == 0 and "the render is black on the sphere" in err


def test_a_render_that_is_not_finite_is_an_error_never_an_image():
    scene = default_scene(32)
    hot = Scene(scene.camera, scene.sphere, (Light("point", position=(2.0, 2.0, 4.0), intensity=1e39),))
    with pytest.raises(InputError, match="the render is not finite on .* sphere pixels"):
        render(Material.from_table("gold", 0.3), hot)


def test_nan_is_not_written_to_an_integer_image(tmp_path):
    pixels = np.full((8, 8, 3), 0.5, np.float32)
    pixels[2, 3, 1] = np.nan
    with pytest.raises(InputError, match=r"the pixels hold 1 NaN or Inf values, which an integer \.png cannot"):
        write_image(tmp_path / "x.png", pixels)
    assert not (tmp_path / "x.png").exists()
    write_image(tmp_path / "x.exr", pixels)          # a float file keeps them, as a photo's EXR may


def test_demo_help_says_one_percent(capsys):
    with pytest.raises(SystemExit):
        main(["demo", "--help"])
    out = capsys.readouterr().out
    assert "with 1% noise" in out and "%%" not in out


@pytest.mark.parametrize("text, message", [
    ("[" * 100000 + "]" * 100000, "nests arrays or objects 100000 deep, more than the 64"),
    ('{"camera": {"width": ' + "9" * 5000 + '}, "lights": []}', "holds an integer of more than 4300 digits"),
])
def test_json_that_would_break_the_parser_is_refused(tmp_path, capsys, text, message):
    scene = tmp_path / "scene.json"
    scene.write_text(text)
    code = main(["render", "--material", "gold", "--scene", str(scene), "-o", str(tmp_path / "o.exr")])
    err = capsys.readouterr().err
    assert code == 2 and message in err and err.count("\n") == 1 and not (tmp_path / "o.exr").exists()
    dataset = tmp_path / "dataset.json"
    dataset.write_text(text)
    code = main(["fit", str(dataset)])
    err = capsys.readouterr().err
    assert code == 2 and message in err and err.count("\n") == 1


def test_the_python_api_names_its_bad_arguments():
    """What raised TypeError, ValueError or AttributeError from inside the API is an InputError
    (a ValueError) with a one-line message that says what to pass."""
    from pbrfit import fit
    scene = default_scene(32)
    image = render(Material.from_table("gold", 0.3), scene)
    cases = [
        (lambda: fit("gold.exr", scene), "fit() takes pixels, not the path 'gold.exr'; pass read_image(path)"),
        (lambda: fit(image, None), "fit() needs the Scene the image was taken with"),
        (lambda: fit(image, scene.to_dict()), "got dict"),
        (lambda: fit((image * 255).astype(np.uint8), scene), "fit() got an integer array (uint8)"),
        (lambda: fit(image, scene, max_steps=1.5), "max_steps must be a whole number from 1 to 1,000,000, got 1.5"),
        (lambda: fit(image, scene, max_steps=0), "max_steps must be a whole number from 1 to 1,000,000, got 0"),
        # the solver counts steps in int32: 2^31 was an internal error (an overflow) before
        (lambda: fit(image, scene, max_steps=2 ** 31), "max_steps must be a whole number from 1 to 1,000,000"),
        (lambda: render(Material.from_table("gold", 0.3), None), "render() needs a Scene"),
        (lambda: render((0.5, 0.5, 0.5), scene), "render() takes a Material"),
        (lambda: Material.metallic_workflow([0.2, 0.5], 0.0, 0.5), "albedo must be 3 numbers in [0, 1]"),
        (lambda: Material.metallic_workflow([0.2] * 3, "metal", 0.5), "metallic must be a number in [0, 1]"),
        (lambda: write_image("x.png", np.zeros(10)), "pixels of shape (10,); pass (height, width, 3)"),
        (lambda: write_image("x.png", np.zeros((3, 16, 16))), "pixels of shape (3, 16, 16)"),
    ]
    for call, message in cases:
        with pytest.raises(InputError) as info:
            call()
        assert message in str(info.value) and "\n" not in str(info.value), (message, str(info.value))


# --- what was accepted silently, and messages that misled ------------------------------------

def _fails(capsys, argv, message, *absent):
    """``argv`` exits 2 with one line that holds ``message``, and writes none of ``absent``."""
    code = main([str(a) for a in argv])
    err = capsys.readouterr().err
    assert code == 2 and message in err and err.count("\n") == 1, err
    assert not any(p.exists() for p in absent)
    return err


@pytest.fixture(scope="module")
def photos(tmp_path_factory):
    """A DiLiGenT folder of 8 images (48x48) from the camera simulator."""
    from pbrfit.synthetic import simulate_photos
    folder = tmp_path_factory.mktemp("photos") / "ball"
    simulate_photos(folder, n_lights=8, size=48, radius_px=18)
    return folder


@pytest.mark.parametrize("text, message", [
    ("inf 1 1\n" + "1 1 1\n" * 7,
     "light_intensities.txt, line 1: expected three finite numbers r g b > 0, got 'inf 1 1'"),
    ("1 1 1\n" * 3 + "nan 1 1\n" + "1 1 1\n" * 4, "line 4: expected three finite numbers r g b > 0, got 'nan 1 1'"),
    ("1 1 1 1 1 1\n" * 4, "line 1: expected three finite numbers r g b > 0, got '1 1 1 1 1 1'"),
    # the line's number in the file, its comment and blank lines counted
    ("# r g b\n\n" + "1 1 1\n" * 2 + "nan 1 1\n" + "1 1 1\n" * 5,
     "line 5: expected three finite numbers r g b > 0, got 'nan 1 1'"),
    ("1 1 1\n" * 7, "light_intensities.txt: 7 lines for 8 images"),
])
def test_bad_light_intensities_are_named_by_line(tmp_path, photos, capsys, text, message):
    import shutil
    folder = tmp_path / "ball"
    shutil.copytree(photos, folder)
    (folder / "light_intensities.txt").write_text(text)
    _fails(capsys, ["fit", folder, "--json", tmp_path / "r.json"], message, tmp_path / "r.json")


def test_a_bad_light_direction_is_named_by_its_line_in_the_file(tmp_path, photos, capsys):
    """A CSE 455 light file starts with the count of its lights: the line a user must fix is
    counted from the top of the file, that line included."""
    import shutil
    folder = tmp_path / "ball"
    shutil.copytree(photos, folder)
    (folder / "light_directions.txt").write_text("8\n" + "0 0 1\n" * 2 + "0 0 x\n" + "0 0 1\n" * 5)
    _fails(capsys, ["fit", folder, "--json", tmp_path / "r.json"],
           "light_directions.txt, line 4: expected three numbers x y z of a non-zero direction, got '0 0 x'",
           tmp_path / "r.json")


def test_an_exposure_beyond_float32_is_refused_and_a_wrong_one_is_named(tmp_path, capsys):
    scene = default_scene(48).to_dict()
    write_image(tmp_path / "gold.exr", render(Material.from_table("gold", 0.5), default_scene(48)))
    (tmp_path / "s.json").write_text(json.dumps({**scene, "camera": {**scene["camera"], "exposure": 64}}))
    _fails(capsys, ["fit", tmp_path / "gold.exr", "--scene", tmp_path / "s.json", "--json", tmp_path / "r.json"],
           "camera.exposure 64 stops times lights[0]'s power is 2.95e+20, beyond the 1e+15", tmp_path / "r.json")
    # ten stops too bright: the fit is poor and says the image is darker than any render
    (tmp_path / "s.json").write_text(json.dumps({**scene, "camera": {**scene["camera"], "exposure": 10}}))
    assert main(["fit", str(tmp_path / "gold.exr"), "--scene", str(tmp_path / "s.json")]) in (0, 3)
    (tmp_path / "s.json").write_text(json.dumps({**scene, "camera": {**scene["camera"], "exposure": -10}}))
    assert main(["fit", str(tmp_path / "gold.exr"), "--scene", str(tmp_path / "s.json")]) == 3
    assert "times brighter than these lights predict: with the exposure fitted (--scale exposure; " \
        in capsys.readouterr().err


@pytest.mark.parametrize("factor, noise, said", [
    (2.0, 0.0, "the image is 2 times brighter than these lights predict"),
    (0.5, 0.01, "the image is 2 times darker than these lights predict"),
])
def test_an_image_brighter_or_darker_than_its_lights_is_named(factor, noise, said):
    """Red plastic rendered twice too bright (64x64) ended, under the scene's exposure, "not
    converged" at roughness 0.03, a relative RMS of 0.54, and was called "9.2 times darker" (the
    best scale of that broken render); half as bright under 1 % noise it was "converged" at
    roughness 0.50 for 0.4, its albedo halved, and said nothing but its residual of 3.6 times the
    noise. A fit of the exposure explains both (to 1e-7 and to the noise), and is named: the poor
    fit's cause, or a warning. Its exposure is the factor to 1 % (the noise's share of it)."""
    from pbrfit import fit
    from pbrfit.synthetic import add_noise
    scene = default_scene(64)
    image = render(Material.metallic_workflow((0.8, 0.2, 0.1), 0.0, 0.4), scene) * factor
    if noise:
        image = add_noise(image, noise, seed=2)
    result = fit(image, scene)
    text = result.poor_fit if factor > 1 else next(w for w in result.warnings if "these lights predict" in w)
    assert text is not None and said in text and "check camera.exposure" in text
    stops = float(re.search(r"\(exposure [\d.e+]+, ([+-][\d.]+) stops\)", text).group(1))
    assert abs(stops - np.log2(factor)) < 0.015, text
    assert (result.poor_fit is not None) == (factor > 1)


@pytest.fixture(scope="module")
def result(tmp_path_factory):
    """A fit's JSON, and its folder."""
    d = tmp_path_factory.mktemp("result")
    scene = default_scene(48)
    (d / "s.json").write_text(json.dumps(scene.to_dict()))
    write_image(d / "gold.exr", render(Material.from_table("gold", 0.5), scene))
    assert main(["fit", str(d / "gold.exr"), "--scene", str(d / "s.json"), "--json", str(d / "r.json")]) == 0
    return d


@pytest.mark.parametrize("change, message", [
    ({"model": None}, 'r2.json is not a pbrfit fit result: "model" must be one of metallic, specular, got nothing'),
    ({"roughness": "0.3"}, '"roughness" must be a number, got "0.3"'),
    ({"albedo": [0.5, 0.5]}, '"albedo" must be 3 numbers (a JSON list), got [0.5, 0.5]'),
    ({"metallic": True}, '"metallic" must be a number, got true'),
])
def test_a_result_json_with_wrong_fields_is_refused(tmp_path, result, capsys, change, message):
    data = json.loads((result / "r.json").read_text())
    data.update(change)
    data = {k: v for k, v in data.items() if v is not None}
    (tmp_path / "r2.json").write_text(json.dumps(data))
    _fails(capsys, ["export", tmp_path / "r2.json", "-o", tmp_path / "m.gltf"], message, tmp_path / "m.gltf")


def test_export_names_a_format_and_extension_that_disagree(tmp_path, result, capsys):
    _fails(capsys, ["export", result / "r.json", "--to", "mitsuba", "-o", tmp_path / "x.gltf"],
           "x.gltf is named as a gltf file (.gltf) but the format asked for is mitsuba; name it .xml or ask for gltf",
           tmp_path / "x.gltf")
    err = _fails(capsys, ["fit", result / "gold.exr", "--scene", result / "s.json", "--export", tmp_path / "o.fbx"],
                 "cannot tell the export format of", tmp_path / "o.fbx")
    assert "--to" not in err             # fit has no --to
    assert "or pass --to" in _fails(capsys, ["export", result / "r.json", "-o", tmp_path / "o.fbx"], "o.fbx")


def test_a_scene_with_a_byte_order_mark_is_read(tmp_path, result, capsys):
    (tmp_path / "bom.json").write_text((result / "s.json").read_text(), encoding="utf-8-sig")
    assert (tmp_path / "bom.json").read_bytes()[:3] == b"\xef\xbb\xbf"
    assert main(["fit", str(result / "gold.exr"), "--scene", str(tmp_path / "bom.json")]) == 0
    assert "roughness   0.5000" in capsys.readouterr().out


def test_symbolic_links_that_loop_or_dangle_are_named(tmp_path, result, capsys):
    (tmp_path / "loop.exr").symlink_to(tmp_path / "loop.exr")
    (tmp_path / "gone.json").symlink_to(tmp_path / "nowhere.json")
    _fails(capsys, ["fit", tmp_path / "loop.exr", "--scene", result / "s.json"],
           f"image file {tmp_path}/loop.exr is a symbolic link that loops (it leads back to itself)")
    _fails(capsys, ["fit", result / "gold.exr", "--scene", tmp_path / "gone.json"],
           f"scene file {tmp_path}/gone.json is a symbolic link to {tmp_path}/nowhere.json, which does not exist")


@pytest.mark.parametrize("argv, message", [
    (["--linear", "-0.5,2,0.3"],
     "--linear must be 3 numbers >= 0 (colour values are never negative), got -0.5, 2, 0.3"),
    (["--srgb", "-1"], "--srgb must be 3 numbers >= 0"),
    (["--roughness", "0", "--alpha", "0.5"], "pass --roughness or --alpha, not both"),
    (["--srgb", "255,128,0"], "--srgb takes encoded values in [0, 1], got 255, 128, 0; for 8-bit codes divide by 255 "
                              "(--srgb 1, 0.502, 0)"),
    (["--metal-f0", "1,0.71,0.29", "--f82", "0.9,0.8,0.6"], "1 needs an infinite index; pass 0.999 for the nearest"),
    (["--alpha", "1.5"], "--alpha must be in [0, 1] (alpha = roughness^2), got 1.5"),
])
def test_convert_refuses_what_it_used_to_misread(capsys, argv, message):
    _fails(capsys, ["convert", *argv], message)


def test_convert_takes_a_negative_number_as_a_value(capsys):
    assert main(["convert", "--roughness", "-0.5"]) == 2
    assert "roughness must be in [0, 1], got -0.5" in capsys.readouterr().err


@pytest.mark.parametrize("call, message", [
    (lambda C: C.roughness_to_alpha(-0.5), "roughness must be in [0, 1], got -0.5"),
    (lambda C: C.roughness_to_alpha([0.2, 2.0]), "roughness must be in [0, 1], got [0.2, 2.0]"),
    (lambda C: C.k_direct(-1), "roughness must be in [0, 1], got -1.0"),
    (lambda C: C.k_ibl(1.5), "roughness must be in [0, 1], got 1.5"),
    (lambda C: C.alpha_to_roughness(4.0), "alpha must be in [0, 1] (alpha = roughness^2), got 4.0"),
])
def test_conventions_refuse_a_roughness_the_command_line_refuses(call, message):
    """The Python conversions took roughness -0.5 to alpha 0.25 (its square passes for 0.5's) and
    k_direct(-1) to 0 without a word, where `pbrfit convert` refused them."""
    from pbrfit import conventions as C
    with pytest.raises(InputError) as e:
        call(C)
    assert str(e.value) == message


def test_table_reads_the_lines_of_a_batch_jsonl(tmp_path, result, capsys):
    scene = default_scene(48)
    write_image(tmp_path / "cu.exr", render(Material.from_table("copper", 0.4), scene))
    jsonl = tmp_path / "b.jsonl"
    assert main(["fit", str(result / "gold.exr"), str(tmp_path / "cu.exr"), "--scene", str(result / "s.json"),
                 "--jsonl", str(jsonl)]) == 0
    capsys.readouterr()
    assert main(["table", "--from-fits", str(jsonl), "--format", "json"]) == 0
    rows = json.loads(capsys.readouterr().out)
    by_input = {r["result"].rsplit(":", 1)[1].rsplit("/", 1)[-1]: r for r in rows}
    assert set(by_input) == {"gold.exr", "cu.exr"}
    assert abs(by_input["cu.exr"]["roughness"] - 0.4) < 1e-3 and abs(by_input["gold.exr"]["roughness"] - 0.5) < 1e-3


def test_negative_pixels_are_fitted_with_a_warning(tmp_path, result, capsys):
    pixels = read_image(result / "gold.exr").pixels.copy()
    pixels[20:24, 20:24] = -0.5
    write_image(tmp_path / "neg.exr", pixels)
    main(["fit", str(tmp_path / "neg.exr"), "--scene", str(result / "s.json")])
    err = capsys.readouterr().err
    assert (f"pbrfit: warning: {tmp_path}/neg.exr has 16 sphere pixels below -5% of its brightest (down to -0.5): "
            "linear radiance is never negative") in err
    from pbrfit import InputWarning, fit
    with pytest.warns(InputWarning, match="16 sphere pixels below -5%"):
        fit(pixels, default_scene(48))


def test_a_jpeg_is_read_with_its_ringing_clipped_and_a_warning(tmp_path):
    """Gold at quality 95 with its highlight clipped: with only code 255 left out, the ringing
    around the highlight (codes 249-254) pulled F0 to 0.69 for a truth of 1.0 (0.31 off); with
    the JPEG rule it comes back within 0.02 (0.004 measured; 0.02 leaves room for another
    libjpeg's rounding)."""
    import OpenImageIO as oiio

    from pbrfit import InputWarning, fit
    from pbrfit.conventions import linear_to_srgb
    scene, gold = default_scene(128), Material.from_table("gold", 0.3)
    linear = render(gold, scene)
    codes = np.round(np.asarray(linear_to_srgb(np.clip(linear, 0, 1))) * 255).astype(np.uint8)
    path = str(tmp_path / "gold.jpg")
    out, spec = oiio.ImageOutput.create(path), oiio.ImageSpec(128, 128, 3, oiio.UINT8)
    spec.attribute("Compression", "jpeg:95")
    assert out.open(path, spec) and out.write_image(codes)
    out.close()
    with pytest.warns(InputWarning, match="is a JPEG: lossy compression biases highlights"):
        image = read_image(path)
    assert image.clipped.sum() > 1.5 * (codes == 255).any(-1).sum()     # the ring around the highlight
    result = fit(image, scene)
    assert np.abs(np.subtract(result.material.f0, gold.f0)).max() < 0.02
    assert abs(result.material.roughness - 0.3) < 0.01


def test_skip_failed_without_resume_is_refused(tmp_path, result, capsys):
    """--skip-failed only means something to --resume; alone it was ignored without a word."""
    _fails(capsys, ["fit", result / "gold.exr", "--scene", result / "s.json", "--jsonl", tmp_path / "r.jsonl",
                    "--skip-failed"], "--skip-failed keeps the failed lines of a file --resume continues; add --resume",
           tmp_path / "r.jsonl")


def test_an_up_along_the_view_is_refused_with_a_direction_across_it(tmp_path, capsys):
    """A pinhole looking along y with up (0, 1, 0): the fix offered is a direction across the view
    (it offered (0, 1, 0), the very vector refused)."""
    from pbrfit import InputError, Scene
    camera = {"width": 16, "height": 16, "projection": "perspective", "fov": 40, "position": [0, -5, 0],
              "target": [0, 0, 0], "up": [0, 1, 0]}
    with pytest.raises(InputError, match=r"along the viewing direction; give a direction across it \(e.g. \[0, 0, 1\]"):
        Scene.from_dict({"camera": camera, "lights": [{"type": "directional", "direction": [0, 0, 1]}]})


def test_fill_without_maps_is_refused_and_a_depth_of_three_channels_too(tmp_path, result, capsys):
    """--fill only means something to --maps (it was ignored); a depth map whose channels differ
    (an image or a normal map given as --depth) is refused by name (it was read as its red
    channel, and the fit came out poor)."""
    _fails(capsys, ["fit", result / "gold.exr", "--scene", result / "s.json", "--fill", "uniform"],
           "--fill chooses how --maps fills a pixel's roughness; add --maps OUT_DIR")
    from pbrfit.normals import read_depth
    rgb = np.random.default_rng(0).uniform(size=(8, 8, 3)).astype(np.float32)
    write_image(tmp_path / "d.exr", rgb)
    with pytest.raises(InputError, match="has channels that differ"):
        read_depth(tmp_path / "d.exr", (8, 8))
    write_image(tmp_path / "z.exr", np.repeat(rgb[..., :1], 3, -1))
    np.testing.assert_array_equal(read_depth(tmp_path / "z.exr", (8, 8)), rgb[..., 0])


def test_a_table_to_dash_goes_to_standard_output(tmp_path, capsys, monkeypatch):
    """``table -o -``: the table on standard output, as without -o (it wrote a file named "-")."""
    monkeypatch.chdir(tmp_path)
    assert main(["table", "--material", "gold", "-o", "-"]) == 0
    assert "gold" in capsys.readouterr().out.lower() and not (tmp_path / "-").exists()


def test_an_image_a_billion_times_darker_than_its_lights():
    """Red plastic at 1e-9 of its render crashed (numpy's LinAlgError from float32 sums that
    overflow in the units of the image's mean: exit 1), with or without a fitted exposure. Under
    a fitted exposure the scene's exposure is moved to the image by whole stops first, and the
    fit is the one at 1 (F0 and roughness within 1e-4, the exposure within 1e-4 of 1e-9: float32
    rounding); under the scene's own exposure it is refused, saying how far; a batch fits it as
    fit() does, beside its other images."""
    from pbrfit import fit, fit_batch
    scene = default_scene(64)
    truth = Material.metallic_workflow((0.8, 0.2, 0.1), 0.0, 0.4)
    dark = render(truth, scene) * 1e-9
    r = fit(dark, scene, scale="exposure")
    assert r.converged and abs(r.material.roughness - 0.4) < 1e-4
    np.testing.assert_allclose(r.material.albedo, truth.albedo, atol=1e-4)
    assert abs(r.exposure / 1e-9 - 1) < 1e-4 and r.stderr["exposure"] < 1e-12
    with pytest.raises(InputError, match=r"the image is 2\.\d+e\+09 times darker than a white sphere under these "
                                         r"lights \(its mean 1\.\d+e-10\), beyond what float32 fits; check "
                                         "camera.exposure"):
        fit(dark, scene)
    with pytest.raises(InputError, match=r"the image is 2\.\d+e\+21 times darker than a white sphere"):
        fit(render(truth, scene) * 1e-21, scene, scale="exposure")     # (beyond the 64 stops of a camera's exposure)
    out = fit_batch([dark, render(truth, scene), dark], scene)
    assert [type(o).__name__ for o in out] == ["FitFailure", "FitResult", "FitFailure"]
    assert out[0].message.startswith("the image is 2.") and out[1].converged
    for o in fit_batch([dark, render(truth, scene)], scene, scale="exposure"):
        assert o.converged and abs(o.material.roughness - 0.4) < 1e-4
