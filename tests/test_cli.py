"""The pbrfit command line: round trips, the demo, and every bad input's message and exit code."""

import json
import os
import subprocess
import sys

import numpy as np
import pytest

from conftest import write_json
from pbrfit import Material, default_scene, read_image, render, write_image
from pbrfit.cli import main


@pytest.fixture(scope="module")
def scene_file(tmp_path_factory):
    return write_json(tmp_path_factory.mktemp("scene") / "small.json", default_scene(64).to_dict())


def run(capsys, *argv):
    code = main([str(a) for a in argv])
    out, err = capsys.readouterr()
    return code, out, err


def test_help_lists_every_command():
    out = subprocess.run([sys.executable, "-m", "pbrfit.cli", "--help"], capture_output=True,
                         text=True, check=True).stdout
    for command in ("render", "fit", "demo", "table", "calibrate-lights"):
        assert command in out
    for command in ("render", "fit", "demo", "table", "calibrate-lights"):
        sub = subprocess.run([sys.executable, "-m", "pbrfit.cli", command, "--help"],
                             capture_output=True, text=True, check=True).stdout
        assert "example" in sub and f"pbrfit {command}" in sub


def test_render_then_fit_round_trip(tmp_path, capsys, scene_file):
    exr, png, result = tmp_path / "gold.exr", tmp_path / "gold.png", tmp_path / "gold.json"
    code, out, _ = run(capsys, "render", "--material", "gold", "--roughness", "0.35",
                       "--scene", scene_file, "-o", exr)
    assert code == 0 and exr.exists()
    truth = render(Material.from_table("gold", 0.35), default_scene(64))
    assert np.array_equal(read_image(exr).pixels, truth)

    code, out, _ = run(capsys, "fit", exr, "--scene", scene_file, "--json", result,
                       "--plot", tmp_path / "fit.png")
    assert code == 0
    assert "roughness" in out and "f0 (sRGB)" in out and "converged" in out
    d = json.loads(result.read_text())
    assert np.allclose(d["f0"], [1.0, 0.71, 0.29], atol=2e-3)
    assert d["roughness"] == pytest.approx(0.35, abs=2e-3) and d["converged"] is True
    assert (tmp_path / "fit.png").stat().st_size > 10_000

    # dim it so that nothing clips, add 1% noise, write 16-bit sRGB, fit again
    dim = json.loads(open(scene_file).read())
    dim["camera"]["exposure"] = -3
    dim_file = write_json(tmp_path / "dim.json", dim)
    code, _, _ = run(capsys, "render", "--material", "gold", "--roughness", "0.35", "--scene", dim_file,
                     "--noise", "0.01", "--seed", "4", "-o", png)
    assert code == 0 and read_image(png).bits == 16
    code, _, _ = run(capsys, "fit", png, "--scene", dim_file, "--json", tmp_path / "png.json")
    d = json.loads((tmp_path / "png.json").read_text())
    assert np.allclose(d["f0"], [1.0, 0.71, 0.29], atol=0.02) and abs(d["roughness"] - 0.35) < 0.03


def test_render_workflow_options(tmp_path, capsys, scene_file):
    code, _, _ = run(capsys, "render", "--f0", "0.05,0.05,0.05", "--diffuse", "0.1,0.4,0.7",
                     "--roughness", "0.3", "--scene", scene_file, "-o", tmp_path / "s.exr")
    assert code == 0
    expected = render(Material.specular_workflow((0.05,) * 3, (0.1, 0.4, 0.7), 0.3), default_scene(64))
    assert np.array_equal(read_image(tmp_path / "s.exr").pixels, expected)
    code, _, _ = run(capsys, "fit", tmp_path / "s.exr", "--scene", scene_file, "--model", "specular",
                     "--json", tmp_path / "s.json")
    d = json.loads((tmp_path / "s.json").read_text())
    assert d["metallic"] is None and np.allclose(d["diffuse"], [0.1, 0.4, 0.7], atol=2e-3)


def test_demo_recovers_gold(tmp_path, capsys):
    code, out, _ = run(capsys, "demo", "--json", tmp_path / "demo.json")
    assert code == 0
    assert "truth" in out and "F0 (linear)" in out
    d = json.loads((tmp_path / "demo.json").read_text())
    assert np.allclose(d["f0"], [1.00, 0.71, 0.29], atol=0.01)
    assert d["roughness"] == pytest.approx(0.35, abs=0.01)


def _bad_scene(tmp_path, name, data):
    return write_json(tmp_path / name, data)


LIGHT = {"type": "point", "position": [2, 2, 4], "intensity": 20}


@pytest.mark.parametrize("case, message", [
    ("missing image", "image file {tmp}/nope.exr does not exist; check the path"),
    ("unreadable image", "cannot read image {tmp}/junk.png"),
    ("size mismatch", "is 32x32 pixels but the scene's camera is 64x64; pass a scene whose camera matches"),
    ("nan pixels", "has 1 NaN or Inf pixels; repair the image"),
    ("sphere off image", "the sphere covers no pixel of the image"),
    ("invalid json", "is not valid JSON"),
    ("no lights", "missing field lights; add a list with at least one light"),
    ("negative intensity", "lights[0].intensity must be >= 0, got -2"),
    ("zero radius", "sphere.radius must be > 0, got 0"),
    ("light inside sphere", "is inside the sphere (distance 0.5 <= radius 1); move the light outside it"),
    ("unknown material", "unknown material 'unobtainium'; choose one of water, plastic_low"),
    ("existing output", "already exists; pass --force to overwrite it"),
])
def test_bad_input_exits_2_with_one_line(tmp_path, capsys, scene_file, case, message):
    good = tmp_path / "good.exr"
    write_image(good, render(Material.from_table("gold", 0.5), default_scene(64)))
    fit_args = None
    if case == "missing image":
        fit_args = [tmp_path / "nope.exr", "--scene", scene_file]
    elif case == "unreadable image":
        (tmp_path / "junk.png").write_bytes(b"\x89PNG not really")
        fit_args = [tmp_path / "junk.png", "--scene", scene_file]
    elif case == "size mismatch":
        write_image(tmp_path / "small.exr", np.ones((32, 32, 3)))
        fit_args = [tmp_path / "small.exr", "--scene", scene_file]
    elif case == "nan pixels":
        img = read_image(good).pixels.copy()
        img[10, 10, 1] = np.nan
        write_image(tmp_path / "nan.exr", img)
        fit_args = [tmp_path / "nan.exr", "--scene", scene_file]
    elif case == "sphere off image":
        s = _bad_scene(tmp_path, "s.json", {"camera": {"width": 64}, "sphere": {"center": [9, 0, 0]}, "lights": [LIGHT]})
        fit_args = [good, "--scene", s]
    elif case == "invalid json":
        (tmp_path / "s.json").write_text("{oops")
        fit_args = [good, "--scene", tmp_path / "s.json"]
    elif case == "no lights":
        fit_args = [good, "--scene", _bad_scene(tmp_path, "s.json", {"camera": {"width": 64}})]
    elif case == "negative intensity":
        fit_args = [good, "--scene", _bad_scene(tmp_path, "s.json", {"lights": [{**LIGHT, "intensity": -2}]})]
    elif case == "zero radius":
        fit_args = [good, "--scene", _bad_scene(tmp_path, "s.json", {"sphere": {"radius": 0}, "lights": [LIGHT]})]
    elif case == "light inside sphere":
        fit_args = [good, "--scene", _bad_scene(tmp_path, "s.json", {"lights": [{**LIGHT, "position": [0, 0.5, 0]}]})]
    if case == "unknown material":
        argv = ["render", "--material", "unobtainium", "-o", tmp_path / "u.exr"]
        out_file = tmp_path / "u.exr"
    elif case == "existing output":
        (tmp_path / "r.json").write_text("keep me")
        argv = ["fit", good, "--scene", scene_file, "--json", tmp_path / "r.json"]
        out_file = None
    else:
        argv = ["fit", *fit_args, "--json", tmp_path / "out.json"]
        out_file = tmp_path / "out.json"
    code, out, err = run(capsys, *argv)
    assert code == 2
    assert err.startswith("pbrfit: error: ") and err.count("\n") == 1, err
    assert message.format(tmp=tmp_path) in err
    assert "Traceback" not in err
    if out_file is not None:
        assert not out_file.exists()
    if case == "existing output":
        assert (tmp_path / "r.json").read_text() == "keep me"
    leftovers = [f for f in os.listdir(tmp_path) if f.startswith(".")]
    assert leftovers == []


def test_console_script_exit_code_and_debug(tmp_path):
    missing = str(tmp_path / "none.exr")
    proc = subprocess.run([sys.executable, "-m", "pbrfit.cli", "fit", missing], capture_output=True, text=True)
    assert proc.returncode == 2 and "Traceback" not in proc.stderr
    proc = subprocess.run([sys.executable, "-m", "pbrfit.cli", "--debug", "fit", missing],
                          capture_output=True, text=True)
    assert proc.returncode != 0 and "Traceback" in proc.stderr and "InputError" in proc.stderr


def test_truncated_png_gives_exactly_one_line(tmp_path):
    # libpng prints its own complaint to the process's stderr; pbrfit's line is the only one.
    good = tmp_path / "g.png"
    write_image(good, np.full((16, 16, 3), 0.5))
    bad = tmp_path / "t.png"
    bad.write_bytes(good.read_bytes()[:-40])
    proc = subprocess.run([sys.executable, "-m", "pbrfit.cli", "fit", str(bad)], capture_output=True, text=True)
    assert proc.returncode == 2
    assert proc.stderr.splitlines() == [f"pbrfit: error: cannot read image {bad} (Read error: hit end "
                                        "of file in png reader); the file may be truncated or corrupt"]


def test_outputs_are_checked_before_any_work(tmp_path, capsys, scene_file):
    good = tmp_path / "g.exr"
    write_image(good, render(Material.from_table("gold", 0.5), default_scene(64)))
    code, _, err = run(capsys, "fit", good, "--scene", scene_file, "--json", tmp_path / "r.json",
                       "--plot", tmp_path / "p.foo")
    assert code == 2 and "cannot write the figure" in err and not (tmp_path / "r.json").exists()
    code, _, err = run(capsys, "fit", good, "--scene", scene_file, "--json", tmp_path / "same.json",
                       "--export", tmp_path / "same.json")
    assert code == 2 and "both write" in err and not (tmp_path / "same.json").exists()
    code, _, err = run(capsys, "render", "--material", "gold", "--noise", "nan", "-o", tmp_path / "n.exr")
    assert code == 2 and "--noise must be a number >= 0" in err


def test_outputs_get_the_usual_file_mode(tmp_path, capsys, scene_file):
    old = os.umask(0o022)
    try:
        code, _, _ = run(capsys, "render", "--material", "gold", "--scene", scene_file, "-o", tmp_path / "m.png")
    finally:
        os.umask(old)
    assert code == 0 and (os.stat(tmp_path / "m.png").st_mode & 0o777) == 0o644
