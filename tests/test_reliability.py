"""What used to pass as success or fail as an internal error: values that overflow float32,
directions that underflow, NaN written to integer images, black renders (issue: reliability)."""

import json

import numpy as np
import pytest

from pbrfit import InputError, Light, Material, Scene, default_scene, render, write_image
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
    from pbrfit import read_image
    pixels = read_image(out).pixels
    assert np.isfinite(pixels).all() and pixels.max() > 0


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
        (lambda: fit(image, scene, max_steps=1.5), "max_steps must be a whole number >= 1, got 1.5"),
        (lambda: fit(image, scene, max_steps=0), "max_steps must be a whole number >= 1, got 0"),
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
