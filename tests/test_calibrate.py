"""Light calibration from a chrome ball (pbrfit.calibrate) when the ball shows more than its
light: a second bright blob (a window, a lamp, a second light) and a mask that is off."""

import json

import numpy as np
import pytest

from pbrfit import read_image, write_image
from pbrfit.calibrate import calibrate_lights
from pbrfit.cli import main
from pbrfit.synthetic import simulate_chrome


def _angles(a, b):
    return np.degrees(np.arccos(np.clip(np.sum(a * b, -1), -1, 1)))


@pytest.fixture(scope="module")
def chrome(tmp_path_factory):
    """8 lights on a 64x64 8-bit chrome ball (roughness 0.1, highlights clipped at 200x white)."""
    folder = tmp_path_factory.mktemp("chrome") / "ball"
    truth = np.array(simulate_chrome(folder, n_lights=8, size=64, radius_px=26.0, roughness=0.1,
                                     overexposure=200.0)["directions"])
    return folder, truth


def _with_blob(src, dst, images, at=(30, 12)):
    """A copy of the set with a clipped disc (radius 2.4 px, 21 pixels at white) pasted at pixel
    ``at`` (x, y) into the ``images`` (indices)."""
    dst.mkdir()
    names = (src / "filenames.txt").read_text().split()
    for name in ["filenames.txt", "mask.png"]:
        (dst / name).write_bytes((src / name).read_bytes())
    yy, xx = np.mgrid[0:64, 0:64]
    disc = (xx - at[0]) ** 2 + (yy - at[1]) ** 2 < 6
    for i, name in enumerate(names):
        pixels = read_image(src / name).pixels.copy()
        if i in images:
            pixels[disc] = 1.0
        write_image(dst / name, pixels, bits=8, encoding="srgb")
    return names


def test_a_fixed_reflection_on_every_image_is_left_out(chrome, tmp_path):
    """A clipped reflection at the same place on every image (a window): with several pixels
    at 1.0 the brightest was the first in raster order, the reflection's, so all eight lights
    were its direction (49-138 degrees off) with +- 0.00 deg and no warning. Its pixels are now
    left out, with a warning, and the lights are those of the ball without it (0.06-0.50
    degree off)."""
    folder, truth = chrome
    _with_blob(folder, tmp_path / "two", range(8))
    with pytest.warns(UserWarning, match=r"21 sphere pixels around pixel 30, 12 are bright in at least half of the 8 "
                                         r"chrome images .*: a fixed reflection \(a window, a lamp\), not a light"):
        directions, _, spread, _ = calibrate_lights(tmp_path / "two", uncertainty=True)
    clean, _ = calibrate_lights(folder)
    np.testing.assert_allclose(directions, clean, atol=1e-9)
    assert _angles(directions, truth).max() < 0.55 and spread.min() > 0


def test_a_second_blob_in_one_image_is_named_and_counted_in_its_uncertainty(chrome, tmp_path, capsys):
    """The reflection in one image only: it may be that image's light, so the strongest blob is
    taken (here the reflection: 49 degrees off, as before), the image named, and its uncertainty
    is the angle between the two (it read +- 0.00 deg, with no warning)."""
    folder, truth = chrome
    _with_blob(folder, tmp_path / "one", [3])
    out = tmp_path / "lights.txt"
    assert main(["calibrate-lights", str(tmp_path / "one"), "-o", str(out)]) == 0
    err = capsys.readouterr().err
    assert "warning: chrome image 003.png has 2 bright blobs: the light is taken from the strongest, but another " \
           "(at pixel" in err and err.count("bright blobs") == 1, err
    stated = [float(line.split("+- ")[1].split()[0]) for line in out.read_text().splitlines() if line[0] == "#"]
    directions = np.loadtxt(out)
    other = float(err.split(" deg away")[0].split(" and ")[-1])
    assert other > 10 and stated[3] >= other - 0.05, (stated[3], other)
    assert stated[3] + 0.5 >= _angles(directions[3], truth[3])     # whichever blob it took (0.5: a blob's own error)
    assert max(s for i, s in enumerate(stated) if i != 3) < 1.0


def test_the_stated_mask_allowance_covers_a_mask_one_pixel_off(chrome, tmp_path, capsys):
    """The printed +- was the threshold's sensitivity alone (0.2 degree here) while a mask 1 px
    off moves the lights by degrees; the comment lines and the summary now state what a mask 1
    px off does (each light's move under the mask moved right, moved down and grown, root sum
    of squares), and that figure covers the error of a mask moved 1 px right."""
    folder, truth = chrome
    shifted = tmp_path / "shifted"
    shifted.mkdir()
    for f in folder.iterdir():
        (shifted / f.name).write_bytes(f.read_bytes())
    mask = read_image(folder / "mask.png", encoding="linear").pixels[..., 0] > 0.5
    moved = np.zeros_like(mask)
    moved[:, 1:] = mask[:, :-1]
    write_image(shifted / "mask.png", moved.astype(np.float32), bits=8, encoding="linear", force=True)
    out = tmp_path / "lights.txt"
    assert main(["calibrate-lights", str(shifted), "-o", str(out)]) == 0
    assert "a mask 1 px off would move them by" in capsys.readouterr().out
    lines = [line for line in out.read_text().splitlines() if line[0] == "#"]
    assert lines[0].startswith("# 000.png: +- ") and "not the mask's error, nor the camera model's" in lines[0]
    threshold = np.array([float(line.split("+- ")[1].split()[0]) for line in lines])
    allowance = np.array([float(line.split("; ")[-1].split()[0]) for line in lines])
    error = _angles(np.loadtxt(out), truth)
    assert np.median(error) > 5 * np.median(threshold)        # the threshold alone says far too little
    assert (error <= np.hypot(threshold, allowance)).all(), (error, threshold, allowance)
    assert json.dumps(allowance.tolist())     # finite numbers


def test_a_light_shot_again_is_no_fixed_reflection(chrome, tmp_path):
    """The same light in five of eight images lights the same pixels in half the images; counted
    as a fixed reflection they were left out of its own images, which then took 8.1 degrees off
    (with 'two bright blobs' warned). A fixed reflection's pixels count only where their image
    has another blob besides: here each image has one, and every light is as the ball gives it
    (within 0.55 degree of the truth, as test_a_fixed_reflection_on_every_image_is_left_out's)."""
    import shutil
    import warnings
    folder, truth = chrome
    names = (folder / "filenames.txt").read_text().split()
    again = tmp_path / "again"
    again.mkdir()
    for name in names + ["filenames.txt", "mask.png"]:
        shutil.copy(folder / name, again / name)
    for name in names[4:]:
        shutil.copy(folder / names[0], again / name)
    expected = truth.copy()
    expected[4:] = truth[0]
    with warnings.catch_warnings():
        warnings.simplefilter("error")          # nothing to warn of
        directions, _ = calibrate_lights(again)
    assert _angles(directions, expected).max() < 0.55
