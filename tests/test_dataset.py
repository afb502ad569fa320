"""Photographs: multi-light datasets in both layouts, spheres from masks, chrome-ball light
calibration, robust fits and held-out validation."""

import json
import os
import re
import warnings

import numpy as np
import pytest

from pbrfit import InputError, Material, Scene, read_image, render, write_image
from pbrfit.cli import main
from pbrfit.geometry import pixel_geometry
from pbrfit.photos import fit_circle, fit_dataset, load_dataset, read_directions, sphere_scene
from pbrfit.synthetic import add_noise

W, H, CENTER, RADIUS = 96, 80, (50.0, 38.0), 30.0
PLASTIC = Material.metallic_workflow((0.6, 0.3, 0.1), 0.0, 0.3)
EXPOSURE = 0.37   # unknown to the fit


def _view_scene(base, lights):
    return Scene.from_dict({**base.to_dict(), "lights": lights})


def _directions(n=8):
    out = []
    for i in range(n):
        a, el = 2 * np.pi * i / n, np.radians(25 + 12 * (i % 3))
        out.append([np.cos(a) * np.sin(el), np.sin(a) * np.sin(el), np.cos(el)])
    return np.array(out)


def write_diligent(folder, material, *, exposure, intensities=None, noise=0.01):
    """A DiLiGenT folder rendered by pbrfit: 16-bit linear PNG (bright enough to clip), mask."""
    os.makedirs(folder, exist_ok=True)
    base = sphere_scene(W, H, CENTER, RADIUS)
    dirs = _directions()
    intensities = np.ones((len(dirs), 3)) if intensities is None else intensities
    names = []
    for i, d in enumerate(dirs):
        scene = _view_scene(base, [{"type": "directional", "direction": list(d), "irradiance": 1.0}])
        img = add_noise(render(material, scene) * intensities[i] * exposure, noise, i)
        names.append(f"{i:03d}.png")
        write_image(os.path.join(folder, names[-1]), img, encoding="linear")
    write_image(os.path.join(folder, "mask.png"), pixel_geometry(base).mask.astype(np.float32),
                encoding="linear", bits=8)
    (folder / "filenames.txt").write_text("\n".join(names) + "\n")
    np.savetxt(folder / "light_directions.txt", dirs)
    if intensities is not None:
        np.savetxt(folder / "light_intensities.txt", intensities)
    return folder


def test_circle_fit_is_robust_to_a_ragged_mask():
    geom = pixel_geometry(sphere_scene(W, H, CENTER, RADIUS))
    mask = geom.mask.copy()
    rng = np.random.default_rng(0)
    ys, xs = np.nonzero(mask)
    edge = np.hypot(xs + 0.5 - CENTER[0], ys + 0.5 - CENTER[1]) > RADIUS - 2
    bite = rng.random(edge.sum()) < 0.3          # ragged: a third of the rim bitten off
    mask[ys[edge][bite], xs[edge][bite]] = False
    mask[5:9, 5:9] = True                        # and a speck of dust outside
    cx, cy, r = fit_circle(mask)
    assert abs(cx - CENTER[0]) < 0.5 and abs(cy - CENTER[1]) < 0.5 and abs(r - RADIUS) < 1.0


def test_diligent_layout_with_clipping_noise_and_unknown_exposure(tmp_path):
    folder = write_diligent(tmp_path / "ball", PLASTIC, exposure=EXPOSURE * 6,
                             intensities=np.random.default_rng(1).uniform(0.5, 1.5, (8, 3)))
    dataset = load_dataset(folder)
    assert len(dataset.views) == 8
    result = fit_dataset(dataset)   # defaults: exposure fitted, Huber loss
    assert result.n_clipped > 20    # the highlights clip, and are left out
    assert np.allclose(result.f0, PLASTIC.f0, atol=0.02)
    assert np.allclose(result.material.albedo, PLASTIC.albedo, atol=0.02)
    assert result.material.roughness == pytest.approx(0.3, abs=0.03)
    assert result.exposure == pytest.approx(EXPOSURE * 6, rel=0.02)
    assert len(result.images) == 8 and all(im["relative_rms"] < 0.05 for im in result.images)


def test_diligent_gold_with_known_intensities(tmp_path):
    gold = Material.from_table("gold", 0.35)
    folder = write_diligent(tmp_path / "gold", gold, exposure=1.0,
                             intensities=np.random.default_rng(2).uniform(0.2, 0.4, (8, 3)))
    result = fit_dataset(load_dataset(folder), scale="none")
    assert np.allclose(result.f0, gold.f0, atol=0.02)
    assert result.material.roughness == pytest.approx(0.35, abs=0.03)


def test_json_layout_point_lights_and_holdout(tmp_path, capsys):
    base = sphere_scene(W, H, CENTER, RADIUS)
    images = []
    for i in range(6):
        a = 2 * np.pi * i / 6
        lights = [{"type": "point", "position": [3 * np.cos(a), 3 * np.sin(a), 4.0], "intensity": 150.0}]
        img = add_noise(render(PLASTIC, _view_scene(base, lights)) * EXPOSURE, 0.01, 10 + i)
        write_image(tmp_path / f"v{i}.png", img, bits=16)           # sRGB-encoded
        images.append({"file": f"v{i}.png", "lights": lights})
    spec = {"images": images, "encoding": "srgb",
            "sphere": {"center_px": list(CENTER), "radius_px": RADIUS}}
    (tmp_path / "ds.json").write_text(json.dumps(spec))
    code = main(["fit", str(tmp_path / "ds.json"), "--holdout", "0.34", "--json", str(tmp_path / "r.json"),
                 "--plot", str(tmp_path / "r.png")])
    out = capsys.readouterr().out
    assert code == 0 and "held out" in out and "held-out relative rms" in out
    r = json.loads((tmp_path / "r.json").read_text())
    assert r["clipped_pixels"] > 10  # the highlights clip in the 16-bit PNG files
    assert np.allclose(r["f0"], PLASTIC.f0, atol=0.02) and abs(r["roughness"] - 0.3) < 0.03
    assert r["exposure"] == pytest.approx(EXPOSURE, rel=0.02)
    h = r["holdout"]
    assert len(h["test_images"]) == 2 and h["relative_rms"] < 0.03 < h["lambertian_relative_rms"]
    assert {im["role"] for im in r["images"]} == {"fit", "held out"} and len(r["images"]) == 6
    assert r["stderr"]["exposure"] > 0 and (tmp_path / "r.png").stat().st_size > 10_000


def test_sphere_found_from_the_images_without_a_mask(tmp_path):
    folder = write_diligent(tmp_path / "nomask", PLASTIC, exposure=1.0)
    os.remove(folder / "mask.png")
    dataset = load_dataset(folder)
    assert dataset.mask is None
    expected = sphere_scene(W, H, CENTER, RADIUS).sphere
    assert np.allclose(dataset.scene.sphere.center, expected.center, atol=0.03)
    assert dataset.scene.sphere.radius == 1.0
    assert dataset.scene.camera.extent == pytest.approx(sphere_scene(W, H, CENTER, RADIUS).camera.extent, rel=0.03)


def test_metal_under_unknown_exposure_is_flagged(tmp_path):
    folder = write_diligent(tmp_path / "g", Material.from_table("gold", 0.3), exposure=0.5)
    result = fit_dataset(load_dataset(folder))
    assert not result.identifiable
    assert any(("trade off" in w or "known only up to a common factor" in w) and "exposure" in w
               for w in result.warnings), result.warnings


# --- the real photographs -------------------------------------------------------------------

@pytest.fixture(scope="module")
def photos(shared_data):
    return shared_data / "photos" / "cse455_chrome_gray"


def test_calibrate_lights_matches_the_measured_directions(photos, tmp_path, capsys):
    out = tmp_path / "lights.txt"
    assert main(["calibrate-lights", str(photos / "chrome"), "-o", str(out)]) == 0
    ours, ref = read_directions(str(out)), read_directions(str(photos / "lights.txt"))
    angles = np.degrees(np.arccos(np.clip(np.sum(ours * ref, 1), -1, 1)))
    assert len(ours) == 12 and np.median(angles) <= 3.0, angles


def test_grey_sphere_fit_beats_the_lambertian_baseline(photos, tmp_path):
    from pbrfit.calibrate import calibrate_lights
    directions, _ = calibrate_lights(photos / "chrome")
    spec = {"images": [{"file": str(photos / "gray" / f"gray.{i}.tga"),
                        "lights": [{"type": "directional", "direction": d.tolist(), "irradiance": 1.0}]}
                       for i, d in enumerate(directions)],
            "mask": str(photos / "gray" / "gray.mask.tga"), "encoding": "linear"}
    (tmp_path / "gray.json").write_text(json.dumps(spec))
    result = fit_dataset(load_dataset(tmp_path / "gray.json"), holdout=0.5)
    assert result.converged
    h = result.holdout
    assert h["relative_rms"] <= h["lambertian_relative_rms"], h
    assert result.exposure is not None and result.exposure > 0


def test_the_grey_sphere_under_its_own_lights_converges_under_the_linear_loss(photos):
    """The README's "Which loss" says the losses agree on the grey sphere; under the set's own
    lights.txt the linear loss stopped after four rounds of the active set, "not converged", at
    albedo 1, roughness 1: a held-out error of 0.0635, no better than a Lambertian sphere's
    (0.0646). Its first solve leaves the box on every parameter and the set settles in the
    sixth round, at 0.0525 (Huber's 0.0524): within 3 % of Huber's, as the README says."""
    linear, huber = (fit_dataset(load_dataset(photos / "gray"), holdout=0.5, loss=loss, model="metallic")
                     for loss in ("linear", "huber"))
    assert linear.converged and huber.converged
    assert linear.holdout["relative_rms"] <= 1.03 * huber.holdout["relative_rms"], (linear.holdout, huber.holdout)
    assert linear.holdout["relative_rms"] < 0.9 * linear.holdout["lambertian_relative_rms"]


def test_the_specular_workflow_does_at_least_as_well_as_the_metallic_one(photos):
    """The specular workflow holds the metallic one (F0 tied to the albedo): started from the
    profile, the grey sphere's specular fit settled on F0 1 and no diffuse colour, held out
    0.0643 against the metallic fit's 0.0524 (a Lambertian sphere: 0.0646). Started from the
    metallic fit's solution it can only lower the training cost, and predicts the held-out
    images as well (within 1 %, the margin by which the simpler is kept)."""
    r = fit_dataset(load_dataset(photos / "gray"), holdout=0.5)
    scores = r.model_choice["candidates"]
    assert scores["specular"]["held_out_relative_rms"] <= 1.01 * scores["metallic"]["held_out_relative_rms"], scores
    # (the BIC counts its two more parameters: 2 log(residuals) above the same cost)
    assert scores["specular"]["bic"] <= scores["metallic"]["bic"] + 2 * np.log(3 * r.samples) + 1.0, scores


def test_the_photographs_poor_fits_name_their_causes(photos):
    """The chrome ball mirrors its room (light no point light explains: not the encoding, which
    decoding as sRGB would make worse); the grey sphere decoded as sRGB is the encoding, although
    its error is lopsided too (its lights come from one side). A fifth of the pixels each, the
    brightest kept (--max-samples), as their causes do not depend on it."""
    chrome = fit_dataset(load_dataset(photos / "chrome"), max_samples=20000)
    assert "light from elsewhere" in chrome.poor_fit and "encoding" not in chrome.poor_fit
    grey = fit_dataset(load_dataset(photos / "gray", encoding="srgb"), max_samples=20000)
    assert grey.poor_fit.endswith("it looks linear but was decoded as sRGB; pass --encoding linear "
                                  "(encoding='linear' from Python)")


def test_a_cropped_exr_in_a_set_is_refused_not_fitted_as_black(tmp_path):
    """An EXR whose data window holds only part of its display window is read whole, 0 outside
    its data (a single image's fit leaves those pixels out); a photo set's samples, refinement
    and maps took the zeros as black pixels: 003 cut to its left half made the set a poor fit
    blamed on that image's light. It is refused, as the smaller image was before."""
    import OpenImageIO as oiio
    folder = write_diligent(tmp_path / "d", PLASTIC, exposure=1.0)
    half = np.ascontiguousarray(read_image(folder / "003.png", encoding="linear").pixels[:, :W // 2])
    spec = oiio.ImageSpec(W // 2, H, 3, "float")
    spec.full_x, spec.full_y, spec.full_width, spec.full_height = 0, 0, W, H
    out = oiio.ImageOutput.create(str(folder / "003.exr"))
    out.open(str(folder / "003.exr"), spec)
    out.write_image(half)
    out.close()
    (folder / "filenames.txt").write_text((folder / "filenames.txt").read_text().replace("003.png", "003.exr"))
    with pytest.raises(InputError, match=f"image 003.exr holds {H * (W // 2)} of its {W}x{H} pixels \\(its "
                                         "data window is smaller than its display window\\); a photo set takes "
                                         "whole images"):
        load_dataset(folder)


# --- bad input --------------------------------------------------------------------------------

@pytest.mark.parametrize("case, message", [
    ("missing image", "image 003.png listed in filenames.txt is missing"),
    ("light count", "7 light directions for 8 images"),
    ("mask size", "but the images are 96x80; use a mask of the images' size"),
    ("empty mask", "has no pixels (nothing is white)"),
    ("no folder", "does not exist; pass a DiLiGenT folder or a dataset JSON"),
])
def test_bad_datasets_exit_2(tmp_path, capsys, case, message):
    folder = write_diligent(tmp_path / "d", PLASTIC, exposure=1.0)
    if case == "missing image":
        os.remove(folder / "003.png")
    elif case == "light count":
        np.savetxt(folder / "light_directions.txt", _directions()[:7])
    elif case == "mask size":
        write_image(folder / "mask.png", np.ones((10, 10)), encoding="linear", bits=8, force=True)
    elif case == "empty mask":
        write_image(folder / "mask.png", np.zeros((H, W)), encoding="linear", bits=8, force=True)
    target = str(tmp_path / "nothing.json") if case == "no folder" else str(folder)
    assert main(["fit", target]) == 2
    err = capsys.readouterr().err
    assert message in err and err.count("\n") == 1, err


def test_chrome_image_without_highlight_exits_2(tmp_path, capsys):
    folder = write_diligent(tmp_path / "c", Material.metallic_workflow((0.5,) * 3, 0.0, 1.0), exposure=1.0)
    assert main(["calibrate-lights", str(folder), "-o", str(tmp_path / "l.txt")]) == 2
    err = capsys.readouterr().err
    assert "no highlight in chrome image 000.png" in err and not (tmp_path / "l.txt").exists()


def test_dataset_json_point_lights_are_checked_against_the_real_sphere(tmp_path, capsys):
    write_image(tmp_path / "a.png", np.full((H, W, 3), 0.2))
    spec = {"images": [{"file": "a.png", "lights": [{"type": "point", "position": [0.5, 0.0, 0.5],
                                                     "intensity": 1}]}],
            "sphere": {"center_px": [10.0, 10.0], "radius_px": 5.0}}
    (tmp_path / "ok.json").write_text(json.dumps(spec))
    dataset = load_dataset(tmp_path / "ok.json")   # (0.5, 0, 0.5) is far from that sphere's centre
    assert dataset.views[0].lights[0].position == (0.5, 0.0, 0.5)
    inside = {**spec, "images": [{"file": "a.png", "lights": [{"type": "point", "intensity": 1,
                                                               "position": list(dataset.scene.sphere.center)}]}]}
    (tmp_path / "in.json").write_text(json.dumps(inside))
    assert main(["fit", str(tmp_path / "in.json")]) == 2
    assert "is inside the sphere" in capsys.readouterr().err
    bad_camera = {**spec, "sphere": {"center": [0, 0, 0], "radius": 1}, "camera": {"width": 10}}
    (tmp_path / "cam.json").write_text(json.dumps(bad_camera))
    assert main(["fit", str(tmp_path / "cam.json")]) == 2
    assert "camera may not hold width or height" in capsys.readouterr().err
    (tmp_path / "latin1.json").write_bytes('{"images": "\xe9"}'.encode("latin-1"))
    assert main(["fit", str(tmp_path / "latin1.json")]) == 2
    assert "cannot read dataset file" in capsys.readouterr().err


def test_from_arrays_refuses_fewer_lights_than_images():
    """Eight images and five lights: refused by name (the images past the fifth were dropped
    without a word), as five images and eight lights are."""
    from pbrfit import InputError
    from pbrfit.photos import Dataset
    images = np.ones((8, 16, 16, 3), np.float32)
    for n_images, n_lights in ((8, 5), (5, 8)):
        with pytest.raises(InputError, match=f"got {n_images} images and {n_lights} lights"):
            Dataset.from_arrays(images[:n_images], [(0.0, 0.0, 1.0)] * n_lights)


def _disc_set(folder, layout, directions, size=48):
    """A dataset of flat grey discs (no render needed: the loaders only read it) in ``layout``,
    one image per light direction; returns what ``load_dataset`` takes."""
    os.makedirs(folder)
    yy, xx = np.mgrid[:size, :size]
    disc = (np.hypot(xx + 0.5 - size / 2, yy + 0.5 - size / 2) < size / 3).astype(np.float32)
    stem = "gray.{i}.exr" if layout == "cse455" else "{i:03d}.exr"
    names = [stem.format(i=i) for i in range(len(directions))]
    for name in names:
        write_image(folder / name, np.repeat(disc[..., None] * 0.5, 3, -1))
    rows = "".join(" ".join(f"{v:g}" for v in d) + "\n" for d in directions)
    if layout == "cse455":
        write_image(folder / "gray.mask.exr", disc)
        (folder / "lights.txt").write_text(f"{len(directions)}\n{rows}")
        return folder
    write_image(folder / "mask.png", disc, encoding="linear", bits=8)
    if layout == "diligent":
        (folder / "filenames.txt").write_text("".join(n + "\n" for n in names))
        (folder / "light_directions.txt").write_text(rows)
        return folder
    spec = {"images": [{"file": n, "lights": [{"type": "directional", "direction": list(d), "irradiance": 1}]}
                       for n, d in zip(names, directions)], "mask": "mask.png"}
    (folder / "dataset.json").write_text(json.dumps(spec))
    return folder / "dataset.json"


@pytest.mark.parametrize("layout", ["diligent", "cse455", "json"])
def test_a_light_pointing_away_from_the_camera_is_warned_of_by_its_line(tmp_path, layout):
    """A light direction with z < 0 (camera coordinates: z towards the camera) lights only a
    crescent at the sphere's edge, and is most likely a sign error: loading says so, naming where
    it was given; a set whose lights all face the camera loads without a warning (it was silent
    either way)."""
    from pbrfit import InputWarning
    good = _disc_set(tmp_path / "good", layout, [(0, 0, 1), (0.6, 0, 0.8), (0, 0.6, 0.8)])
    with warnings.catch_warnings():
        warnings.simplefilter("error", InputWarning)
        load_dataset(good)
    target = _disc_set(tmp_path / "away", layout, [(0, 0, 1), (0.8, 0, -0.6), (0, 0.6, 0.8)])
    where = {"diligent": f"{tmp_path}/away/light_directions.txt, line 2 (001.exr)",
             "cse455": f"{tmp_path}/away/lights.txt, line 3 (gray.1.exr)",
             "json": f"{target}: images[1] (001.exr), lights[0]"}[layout]
    with pytest.warns(InputWarning) as caught:
        assert len(load_dataset(target).views) == 3
    assert [str(w.message) for w in caught] == [
        f"{where}: the light points away from the camera (z = -0.600 < 0 in camera coordinates: x right, y up, "
        "z towards the camera); it lights at most a crescent at the sphere's edge: check the sign of z"]


def test_a_poor_dataset_fit_says_why_in_its_message(tmp_path):
    """Lights whose x is flipped: a poor fit, whose JSON said status "poor fit" beside message
    "converged"; the message now gives the poor fit's cause, as the README says of exit code 3."""
    folder = write_diligent(tmp_path / "flipped", PLASTIC, exposure=1.0)
    np.savetxt(folder / "light_directions.txt", _directions() * [-1, 1, 1])
    result = fit_dataset(load_dataset(folder), model="metallic")
    d = result.to_dict()
    assert d["status"] == "poor fit" and d["converged"] is True, d["message"]
    assert d["message"] == f"poor fit: {d['poor_fit']}" and "relative RMS residual" in d["message"]


def test_a_set_shot_too_bright_says_how_much_of_the_sphere_it_clipped(tmp_path):
    """Eight 8-bit photographs of the simulator's plastic (albedo (0.62, 0.21, 0.09), roughness
    0.3) exposed 20 times too brightly: 74 % of the sphere's pixels (9502 of 12832) have a
    clipped channel, mostly the red alone. Left out whole, the dim rest was explained by a far
    rougher material (0.91 for 0.3, metallic 0.17 for 0, the exposure fitted) and the fit said
    nothing of the clipping. With each clipped channel left out and the pixel's others fitted,
    12504 pixels are fitted and roughness is 0.299 ± 0.001 (metallic 0); the fit still warns
    with the share of pixels with a clipped channel and the fix (so it is not identifiable),
    and says that their unclipped channels are fitted. The same set at its right exposure clips
    its highlights' few pixels and says nothing."""
    from pbrfit.photos.joint import fitted_pixels
    from pbrfit.synthetic import simulate_photos

    for exposure, warned in ((20.0, True), (1.0, False)):
        folder = tmp_path / f"x{exposure:g}"
        simulate_photos(folder, n_lights=8, size=64, radius_px=24.0, bits=8, exposure=exposure)
        dataset = load_dataset(str(folder))
        r = fit_dataset(dataset, model="metallic")
        said = [w for w in r.warnings if "have a clipped channel" in w]
        if warned:
            seen = len(dataset.views) * len(fitted_pixels(dataset)[1])
            assert len(said) == 1 and r.n_clipped > 0.6 * seen, (r.n_clipped, seen, r.warnings)
            assert r.n_pixels > 0.9 * seen          # their unclipped channels are fitted
            assert "only their unclipped channels are fitted" in said[0]
            assert "take the images with less exposure" in said[0] and not r.identifiable
            share = int(said[0].split(" %")[0])
            assert share == round(100 * r.n_clipped / seen), said
            se = r.stderr["roughness"]
            assert abs(r.material.roughness - 0.3) < max(3 * se, 0.01), (r.material.roughness, se)
            assert r.material.metallic < 0.02
        else:
            assert not said and r.n_clipped < 0.05 * r.n_pixels, (r.n_clipped, r.warnings)


def test_a_black_image_is_left_out_of_the_fit_with_a_warning_naming_it(tmp_path, capsys):
    """An image of a set that came out black (its light did not fire) was fitted with the
    others: a poor fit (exit 3) blamed on the scene's lights, the albedo pulled 1.5 % off, its
    JSON row's relative RMS null. It is left out now, with a warning naming it and the JSON's
    ``left_out``, and the others fit the material (strict JSON, no NaN). A set of black
    images only is refused."""
    from pbrfit import read_image
    from pbrfit.synthetic import simulate_photos

    folder = tmp_path / "set"
    truth = simulate_photos(folder, n_lights=8, size=64, radius_px=24.0)
    name = sorted(p.name for p in folder.glob("*.png") if p.name != "mask.png")[3]
    shape = read_image(str(folder / name), encoding="linear").shape
    write_image(folder / name, np.zeros(shape, np.float32), encoding="linear", bits=16, force=True)
    code = main(["fit", str(folder), "--json", str(tmp_path / "r.json")])
    out, err = capsys.readouterr()
    assert code == 0, out + err
    assert f"pbrfit: warning: {folder}: {name} is black (no pixel above 0 on the sphere: did its light fire?) and " \
           "left out of the fit; retake it, or remove it and its light from the set" in err.splitlines()
    assert f"  left out: {name} (a black image: no pixel above 0 on the sphere)" in out.splitlines()

    def refuse(constant):
        raise AssertionError(f"{constant} is not JSON")
    r = json.loads((tmp_path / "r.json").read_text(), parse_constant=refuse)
    assert r["status"] == "converged" and r["left_out"] == {name: "a black image: no pixel above 0 on the sphere"}
    assert name not in [row["file"] for row in r["images"]] and len(r["images"]) == 7
    np.testing.assert_allclose(r["albedo"], truth["material"]["albedo"], rtol=0.005)
    assert abs(r["roughness"] - truth["material"]["roughness"]) < 0.005
    for other in sorted(p.name for p in folder.glob("*.png") if p.name != "mask.png"):
        write_image(folder / other, np.zeros(shape, np.float32), encoding="linear", bits=16, force=True)
    assert main(["fit", str(folder)]) == 2
    assert capsys.readouterr().err.strip() == (f"pbrfit: error: {folder}: every image is black (no pixel above 0 on "
                                               "the sphere); check the exposure and that the lights fired")


def test_a_poor_fit_names_the_images_that_alone_do_not_fit(tmp_path):
    """Two images of twelve swapped in filenames.txt (each under the other's light): the fit is
    poor, and its cause said only "check the scene's lights" while their own rows showed a
    relative RMS of about 0.8 against the others' 0.01; it now names them."""
    from pbrfit.synthetic import simulate_photos

    folder = tmp_path / "set"
    simulate_photos(folder, n_lights=12, size=64, radius_px=24.0)
    names = (folder / "filenames.txt").read_text().split()
    names[3], names[9] = names[9], names[3]
    (folder / "filenames.txt").write_text("\n".join(names) + "\n")
    r = fit_dataset(load_dataset(str(folder)), model="metallic")
    assert r.status == "poor fit", r.status
    assert "2 of the 12 images do not fit where the rest do" in r.poor_fit, r.poor_fit
    said = r.poor_fit.split("do not fit where the rest do: ")[1]
    assert said.index(names[3]) >= 0 and said.index(names[9]) >= 0
    assert sum(name in said for name in names) == 2, said


def test_one_image_recorded_as_srgb_in_a_linear_set_is_named_on_loading_and_in_the_cause(tmp_path, capsys):
    """One PNG of a linear DiLiGenT set tagged sRGB (a cICP chunk) over the same linear codes:
    each file is read as it records, so that one is decoded as sRGB, and the poor fit blamed its
    lights ("their lights are likely wrong or swapped"). Loading now warns that the set is read
    in two encodings, naming it, and the cause names the encoding; read as linear, as the cause
    says, the set fits the material."""
    from pbrfit import read_image
    from pbrfit.conventions import srgb_to_linear
    from pbrfit.synthetic import simulate_photos

    folder = tmp_path / "set"
    truth = simulate_photos(folder, n_lights=8, size=64, radius_px=24.0)
    name = sorted(p.name for p in folder.glob("*.png") if p.name != "mask.png")[3]
    codes = read_image(folder / name, encoding="linear").pixels          # its linear codes, recorded as sRGB
    write_image(folder / name, srgb_to_linear(codes), encoding="srgb", bits=16, force=True)
    assert main(["fit", str(folder)]) == 3
    out, err = capsys.readouterr()
    assert f"pbrfit: warning: {folder}: the images are not all read in one encoding: {name} as sRGB, the other 7 " \
           "as linear (as each file records, else the layout's default); if they were all saved alike, pass " \
           "--encoding linear (or --encoding srgb)" in err.splitlines()
    cause = next(line for line in out.splitlines() if "POOR FIT" in line)
    assert re.fullmatch(rf"  POOR FIT: relative RMS residual [\d.]+: 1 of the 8 images do not fit where the rest do: "
                        rf"{re.escape(name)} \([\d.]+\), against a median relative RMS of [\d.]+: they are read as "
                        "sRGB and the rest as linear: their encoding is likely wrong; pass --encoding linear to read "
                        "them as the rest", cause), cause
    assert main(["fit", str(folder), "--encoding", "linear", "--json", str(tmp_path / "r.json")]) == 0
    r = json.loads((tmp_path / "r.json").read_text())
    np.testing.assert_allclose(r["albedo"], truth["material"]["albedo"], rtol=0.005)
    assert abs(r["roughness"] - truth["material"]["roughness"]) < 0.005


def test_hold_on_the_command_line(tmp_path, capsys):
    """``--hold metallic=0`` fits a set's plastic with its metallic held (the report says
    "(held)", the JSON "held"); it needs one workflow (--model), and a hold that is not NAME=VALUE
    is refused with an example."""
    from pbrfit.synthetic import SHINY_PLASTIC, simulate_photos

    folder = tmp_path / "set"
    simulate_photos(folder, n_lights=8, size=64, radius_px=24.0)
    out = tmp_path / "r.json"
    assert main(["fit", str(folder), "--model", "metallic", "--hold", "metallic=0", "--json", str(out)]) == 0
    report = capsys.readouterr().out
    assert "metallic    0.0000 (held)" in report
    r = json.loads(out.read_text())
    assert r["held"] == {"metallic": 0.0} and r["metallic"] == 0.0 and r["stderr"]["metallic"] is None
    np.testing.assert_allclose(r["albedo"], SHINY_PLASTIC.albedo, rtol=0.05)
    for argv, message in ((["--hold", "metallic=0"], "--hold names the parameters of one workflow: pass --model "
                                                     "metallic or --model specular with it"),
                          (["--model", "metallic", "--hold", "metallic"], "--hold metallic: write NAME=VALUE, e.g. "
                                                                          "--hold metallic=0"),
                          (["--model", "metallic", "--hold", "metallic=0", "--refine-lights"],
                           "--refine-lights solves the lights with every parameter of the material free: it does not "
                           "hold parameters; drop --hold or --refine-lights")):
        assert main(["fit", str(folder), *argv]) == 2
        err = capsys.readouterr().err
        assert message in err and err.count("\n") == 1, err


def _with_offset(folder, offset):
    """The set in ``folder`` with ``offset`` (of white) added to every pixel of its images."""
    from pbrfit import read_image
    for name in (folder / "filenames.txt").read_text().split():
        image = read_image(str(folder / name), encoding="linear")
        write_image(str(folder / name), np.minimum(image.pixels + offset, 1.0), encoding="linear", bits=16, force=True)


def test_a_black_level_is_named_as_one_not_as_the_encoding(tmp_path):
    """A black level of 5 % of white (the simulator's plastic, 16 lights) makes a poor fit
    (relative RMS 0.13), whose cause was "it looks sRGB-encoded but was read as linear; pass
    --encoding srgb": the offset brightens the shadows as sRGB does, and following that advice
    made the fit worse (0.138 -> 0.184). The pixels no light reaches are bright too, which no
    encoding makes them: ``image = a render + b`` explains the images nine times closer than
    any power of the render, and the cause names the black level."""
    from pbrfit.synthetic import simulate_photos

    simulate_photos(tmp_path, n_lights=16, size=96, radius_px=36.0)
    _with_offset(tmp_path, 0.05)
    r = fit_dataset(load_dataset(str(tmp_path)), holdout=0.5)
    assert r.status == "poor fit" and "a black level the camera adds" in r.poor_fit, r.poor_fit
    assert "encoding" not in r.poor_fit and "sRGB" not in r.poor_fit
    b = float(r.poor_fit.split("by about ")[1].split()[0])
    assert 0.03 < b < 0.06, r.poor_fit     # (the fit's albedo takes some of the 0.05)


def test_a_set_with_a_black_level_says_its_residual_is_beyond_its_noise(tmp_path):
    """The simulator's plastic (16 lights, 16-bit) as shot, and with a black level of 2 % of
    white added to every pixel (a camera's offset, or ambient light): the second fits albedo
    (0.705, 0.268, 0.140) for (0.62, 0.21, 0.09), 40-120 of its standard errors off, and was
    "converged" with nothing said, as its relative RMS (0.064) is under the poor-fit floor. Its
    residual is 5.3 times the images' own noise (4.7 held out), and the result says the model
    misses something; the set as shot is at 0.93 (0.96), where 0.8-1.25 allows for the
    estimate's scatter."""
    from pbrfit.synthetic import simulate_photos

    clean = tmp_path / "clean"
    simulate_photos(clean, n_lights=16, size=96, radius_px=36.0)
    offset = tmp_path / "offset"
    simulate_photos(offset, n_lights=16, size=96, radius_px=36.0)
    _with_offset(offset, 0.02)
    r = fit_dataset(load_dataset(str(clean)), holdout=0.5)
    assert 0.8 < r.noise_ratio < 1.25 and 0.8 < r.holdout["noise_ratio"] < 1.25, (r.noise_ratio, r.holdout)
    assert "explains all but the noise" in r.summary()
    r = fit_dataset(load_dataset(str(offset)), holdout=0.5)
    assert r.status == "converged" and r.noise_ratio > 2.5 and r.holdout["noise_ratio"] > 2.5, (r.status,
                                                                                                 r.noise_ratio)
    assert "the model misses something the images hold" in r.summary()


def test_a_white_balance_that_leaves_a_colour_held_by_its_bound_alone_is_not_identifiable(tmp_path):
    """The simulator's plastic (16 lights, 16-bit) fitted with a white balance: per-channel
    scales and the metallic workflow's colours are one unknown but for the Fresnel's weak edge,
    and the fit walks along it until the red albedo meets its bound 1: metallic 0.023 ± 0.00006
    for 0, said "identifiable", no warning. As if free, that red albedo's standard error is 5.5
    (correlation 1.00 with metallic and the red scale): the box alone holds it, and the result
    says the parameters trade off now."""
    from pbrfit.synthetic import simulate_photos

    simulate_photos(tmp_path, n_lights=16, size=96, radius_px=36.0)
    r = fit_dataset(load_dataset(str(tmp_path)), holdout=0.5, scale="white-balance")
    assert not r.identifiable, (r.on_bounds, r.warnings)     # (on its bound or not: where the walk stops)
    said = [w for w in r.warnings if "trade off" in w]
    assert len(said) == 1 and "albedo (red)" in said[0] and "metallic" in said[0], r.warnings


def test_a_mask_the_images_put_too_far_from_the_sphere_is_said_to_be(tmp_path):
    """A mask 2 px too large (dilated; the simulator's plastic, 16 lights): its circle's radius
    is 1.7 px off, the images put the sphere 1.5 px from it, beyond the refinement's 1 px, and
    the refined sphere was dropped without a word (roughness then 18 of its standard errors off).
    It is said now; the set's own mask is refined and says nothing."""
    from scipy import ndimage

    from pbrfit import read_image
    from pbrfit.synthetic import simulate_photos

    simulate_photos(tmp_path, n_lights=16, size=96, radius_px=36.0)
    r = fit_dataset(load_dataset(str(tmp_path)), model="metallic")
    assert r.sphere_px is not None and not any("circle of the mask" in w for w in r.warnings), r.warnings
    mask = read_image(str(tmp_path / "mask.png"), encoding="linear").pixels[..., 0] > 0.5
    write_image(str(tmp_path / "mask.png"), ndimage.binary_dilation(mask, iterations=2).astype(np.float32),
                encoding="linear", bits=8, force=True)
    r = fit_dataset(load_dataset(str(tmp_path)), model="metallic")
    said = [w for w in r.warnings if "circle of the mask" in w]
    assert r.sphere_px is None and len(said) == 1 and "check the mask" in said[0], r.warnings
    moved = float(said[0].split("the sphere ")[1].split(" px")[0])
    assert 1.0 < moved < 3.0, said


def test_a_white_balance_read_as_a_tinted_dielectric_is_said_to_be_one(tmp_path):
    """The simulator's plastic (F0 0.04) photographed with a white balance of (1, 0.85, 1.2)
    that the set does not give: under the default exposure the specular workflow predicts the
    held-out images best, with a tinted F0 (0.039, 0.033, 0.047) ± 3e-5, which no dielectric
    has, and said nothing. It warns now, with the fit that the warning offers: a dielectric
    under a white balance, whose albedo comes back within 1e-3 and its white balance within 1 %."""
    from pbrfit import read_image
    from pbrfit.synthetic import simulate_photos

    simulate_photos(tmp_path, n_lights=16, size=96, radius_px=36.0)
    gain = np.array([1.0, 0.85, 1.2])
    for name in (tmp_path / "filenames.txt").read_text().split():
        image = read_image(str(tmp_path / name), encoding="linear")
        write_image(str(tmp_path / name), np.minimum(image.pixels * gain, 1.0), encoding="linear", bits=16,
                    force=True)
    r = fit_dataset(load_dataset(str(tmp_path)), holdout=0.5)
    said = [w for w in r.warnings if "tinted" in w]
    assert r.model == "specular" and len(said) == 1 and "--hold metallic=0 --scale white-balance" in said[0], r.warnings
    r = fit_dataset(load_dataset(str(tmp_path)), holdout=0.5, model="metallic", hold={"metallic": 0},
                    scale="white-balance")
    assert not r.warnings and np.allclose(r.material.albedo, (0.62, 0.21, 0.09), atol=1e-3), (r.material, r.warnings)
    np.testing.assert_allclose(np.asarray(r.white_balance), gain / gain[1], rtol=0.01)
