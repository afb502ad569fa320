"""Photographs as a camera records them (pbrfit.synthetic.simulate_photos: one light per image,
16-bit, shot and read noise, clipped highlights, unknown exposure, a shiny plastic whose
highlight is a few pixels wide, a ragged mask): the default `pbrfit fit DIR` recovers the
material and predicts held-out images at the simulator's noise floor, in every layout; its
held-out figures are what an independent render of its JSON gives; and inputs that are wrong
end as a poor fit, exit 3.

On the code before every pixel was fitted (a 60000-sample regular grid, bounded colours against
a free exposure) the 96-light DiLiGenT set predicted its held-out images at 2.0x the noise floor
(0.0275 against 0.0139) and the specular workflow ended at F0 0.90 on its roughness bound."""

import dataclasses
import json
import os
import re

import numpy as np
import pytest

from pbrfit import InputWarning, Material, Scene, default_scene, read_image, render, write_image
from pbrfit.cli import main
from pbrfit.geometry import pixel_geometry
from pbrfit.photos import load_dataset, sphere_scene
from pbrfit.synthetic import SHINY_PLASTIC, noise_floor, simulate_photos

N_LIGHTS = 40


@pytest.fixture(scope="module", params=["diligent", "cse455", "json"])
def photo_set(request, tmp_path_factory):
    folder = tmp_path_factory.mktemp(request.param)
    truth = simulate_photos(folder, layout=request.param, n_lights=N_LIGHTS, seed=3)
    target = folder / "dataset.json" if request.param == "json" else folder
    out = folder / "result.json"
    code = main(["fit", str(target), "--holdout", "0.5", "--json", str(out)])
    return truth, target, code, json.loads(out.read_text())


def test_the_default_fit_recovers_the_material_at_the_noise_floor(photo_set):
    truth, _, code, r = photo_set
    assert code == 0 and r["status"] == "converged" and "poor_fit" not in r
    assert abs(r["roughness"] - SHINY_PLASTIC.roughness) < 0.01
    ratio = np.divide(r["f0"], r["diffuse"]) / np.divide(SHINY_PLASTIC.f0, SHINY_PLASTIC.diffuse)
    assert np.all(np.abs(ratio - 1) < 0.05), ratio
    h = r["holdout"]
    floor = noise_floor(truth, h["test_images"])
    # within 5% of what a perfect model scores (the noise), far below a Lambertian sphere
    assert h["relative_rms"] <= 1.05 * floor, (h["relative_rms"], floor)
    assert h["lambertian_relative_rms"] > 5 * h["relative_rms"]
    # the best isotropic BRDF of these bins is no better than the true model
    assert floor < h["limit_relative_rms"] < 2 * floor
    assert r["model_choice"]["chosen"] in ("metallic", "specular")


def _fitted(target, r):
    """The dataset with the sphere the fit reports (refined by the images: ``sphere_px``)."""
    dataset = load_dataset(target)
    cam = dataset.scene.camera
    return dataclasses.replace(dataset, scene=sphere_scene(cam.width, cam.height, r["sphere_px"][:2],
                                                           r["sphere_px"][2]))


def test_the_sphere_is_refined_to_a_twentieth_of_a_pixel(photo_set):
    truth, _, _, r = photo_set
    assert np.abs(np.subtract(r["sphere_px"], [*truth["center_px"], truth["radius_px"]])).max() < 0.05


def test_every_usable_pixel_is_fitted_and_predicted(photo_set):
    truth, target, _, r = photo_set
    dataset = _fitted(target, r)
    geom = pixel_geometry(dataset.scene)
    usable = geom.mask & dataset.mask & (np.hypot(geom.normal[..., 0], geom.normal[..., 1]) <= 0.95)
    # a pixel is fitted where a channel of it is not clipped
    counts = {v.name: int((usable & ~v.image.clipped_channels.all(-1)).sum()) for v in dataset.views}
    rows = {im["file"]: im for im in r["images"]}
    assert all(rows[name]["pixels"] == n for name, n in counts.items())
    train = [name for name in counts if rows[name]["role"] == "fit"]
    assert r["samples"] == sum(counts[name] for name in train)
    assert r["holdout"]["pixels"] == sum(counts[name] for name in r["holdout"]["test_images"])


def test_held_out_figures_match_an_independent_render_of_the_json(photo_set):
    """Render the reported material with the reported exposure (and white balance) under each
    held-out image's light, on every usable pixel, and compare with the image files."""
    _, target, _, r = photo_set
    dataset = _fitted(target, r)
    material = Material.from_dict(r)
    scale = r["exposure"] * (np.asarray(r["white_balance"]) if r["white_balance"] else np.ones(3))
    geom = pixel_geometry(dataset.scene)
    usable = geom.mask & dataset.mask & (np.hypot(geom.normal[..., 0], geom.normal[..., 1]) <= 0.95)
    num = den = 0.0
    for view in dataset.views:
        if view.name not in r["holdout"]["test_images"]:
            continue
        scene = Scene(dataset.scene.camera, dataset.scene.sphere, view.lights)
        on = usable[..., None] & ~view.image.clipped_channels       # every channel not clipped
        pred = (render(material, scene, geometry=r["geometry"]) * scale)[on]
        num += float(np.sum(np.square(pred - view.image.pixels[on])))
        den += float(np.sum(np.square(view.image.pixels[on])))
    assert abs(np.sqrt(num / den) - r["holdout"]["relative_rms"]) < 1e-3


def test_the_specular_workflow_under_an_unknown_exposure_is_no_mirror(photo_set):
    """The plastic ball that came back as an 80% mirror on its roughness bound: the specular
    workflow takes its exposure from the metallic fit and finds the plastic."""
    _, target, _, _ = photo_set
    from pbrfit.photos import fit_dataset
    r = fit_dataset(load_dataset(target), model="specular", refine=False)    # the sphere as the dataset places it
    assert r.converged and r.iterations < 100
    assert np.allclose(r.f0, SHINY_PLASTIC.f0, atol=0.005)
    assert abs(r.material.roughness - SHINY_PLASTIC.roughness) < 0.01
    assert r.scale_from == "metallic fit"
    # its rms is the images' own, the render times the exposure it took against every pixel fitted
    # (it was the rms of the images divided by that exposure); 1% for the float32 residuals
    dataset = load_dataset(target)
    geom = pixel_geometry(dataset.scene)
    usable = geom.mask & (np.hypot(geom.normal[..., 0], geom.normal[..., 1]) <= 0.95)
    if dataset.mask is not None:
        usable &= dataset.mask
    squares = count = 0.0
    for view in dataset.views:
        on = usable[..., None] & ~view.image.clipped_channels       # the channels fitted
        pred = (render(r.material, Scene(dataset.scene.camera, dataset.scene.sphere, view.lights)) * r.exposure)[on]
        squares += float(np.sum(np.square(pred - view.image.pixels[on])))
        count += int(on.sum())
    assert r.exposure > 1.5 or r.exposure < 0.67
    assert abs(r.rms / np.sqrt(squares / count) - 1) < 0.01, (r.rms, np.sqrt(squares / count))


# --- inputs that are wrong: a poor fit, exit 3, and a likely cause --------------------------

def _fit_cli(args, capsys):
    code = main(args)
    out = capsys.readouterr()
    return code, out.out + out.err


@pytest.fixture(scope="module")
def three_light_png(tmp_path_factory):
    folder = tmp_path_factory.mktemp("poor")
    scene = default_scene(64)
    image = render(Material.metallic_workflow((0.7, 0.3, 0.2), 0.0, 0.3), scene)
    path = folder / "plastic.png"
    write_image(path, image, bits=16)                       # sRGB-encoded
    (folder / "scene.json").write_text(json.dumps(scene.to_dict()))
    return folder, path


def test_a_clean_image_is_no_poor_fit_even_with_strict(three_light_png, capsys):
    folder, path = three_light_png
    code, text = _fit_cli(["fit", str(path), "--scene", str(folder / "scene.json"), "--strict"], capsys)
    assert code == 0 and "POOR FIT" not in text and "warning" not in text


def test_the_wrong_scene_is_a_poor_fit(three_light_png, capsys):
    folder, path = three_light_png
    one = {**default_scene(64).to_dict(), "lights": [{"type": "directional", "direction": [0.3, 0.5, 1.0],
                                                      "irradiance": 3.0}]}
    (folder / "one.json").write_text(json.dumps(one))
    code, text = _fit_cli(["fit", str(path), "--scene", str(folder / "one.json")], capsys)
    assert code == 3 and "POOR FIT" in text and "poor fit" in text
    # its error bars are a well-fitting model's: the report says they do not hold for it
    assert "(the ± above are those of a model that explains its images: this one does not" in text


def test_srgb_read_as_linear_is_a_poor_fit_that_names_the_encoding(three_light_png, capsys):
    folder, path = three_light_png
    code, text = _fit_cli(["fit", str(path), "--scene", str(folder / "scene.json"), "--encoding", "linear"],
                          capsys)
    assert code == 3 and "pass --encoding srgb" in text


def test_srgb_gold_read_as_linear_names_the_encoding(tmp_path):
    """A metal's fit bends its lobe towards the encoded image (image ~ render^0.81, not 0.45):
    still the encoding, by how closely the power law holds."""
    from pbrfit import fit
    scene = default_scene(64)
    write_image(tmp_path / "gold.png", render(Material.from_table("gold", 0.35), scene), bits=8)   # sRGB-encoded
    with pytest.warns(InputWarning, match="gold.png records that it is sRGB .* but is read as linear"):
        image = read_image(tmp_path / "gold.png", encoding="linear")     # the file says so first
    r = fit(image, scene)
    assert r.poor_fit is not None and r.poor_fit.endswith("pass --encoding srgb (encoding='srgb' from Python)")


def test_a_mirror_like_ball_reflecting_its_room_is_not_called_srgb(tmp_path):
    """A shiny metal ball also shows its surroundings where no light's highlight falls (the
    CSE 455 chrome ball): the image is brighter than any render in the shadows, as an sRGB image
    read as linear is, but only loosely like a power of the render. The cause named is light
    from elsewhere, not the encoding (decoding these as sRGB makes the fit worse)."""
    from pbrfit import fit
    scene = default_scene(64)
    image = render(Material.metallic_workflow((0.95, 0.95, 0.95), 1.0, 0.25), scene)
    geom = pixel_geometry(scene)
    nx, ny = geom.normal[..., 0], geom.normal[..., 1]
    room = 0.05 * image.max() * (0.6 + 0.4 * np.sin(6 * nx + 1) * np.cos(5 * ny)) * (
        0.5 + 0.5 * np.random.default_rng(0).random(scene.shape))
    r = fit((image + (room * geom.mask)[..., None]).astype(np.float32), scene)
    assert r.poor_fit is not None and "light from elsewhere" in r.poor_fit and "encoding" not in r.poor_fit


def test_an_off_centre_sphere_fitted_without_its_scene_is_a_poor_fit(three_light_png, capsys):
    folder, _ = three_light_png
    moved = {**default_scene(64).to_dict(), "sphere": {"center": [0.25, -0.2, 0.0], "radius": 0.7}}
    image = render(Material.metallic_workflow((0.7, 0.3, 0.2), 0.0, 0.3), Scene.from_dict(moved))
    write_image(folder / "moved.exr", image)
    code, text = _fit_cli(["fit", str(folder / "moved.exr"), "--scene", str(folder / "scene.json")], capsys)
    assert code == 3 and "POOR FIT" in text


@pytest.fixture(scope="module")
def small_set(tmp_path_factory):
    folder = tmp_path_factory.mktemp("small_set")
    simulate_photos(folder, n_lights=16, size=72, radius_px=26.0, seed=5)
    return folder


def test_a_mask_30_px_off_is_a_poor_fit(small_set, tmp_path, capsys):
    folder = tmp_path / "shifted"
    os.makedirs(folder)
    for name in os.listdir(small_set):
        os.link(small_set / name, folder / name) if name != "mask.png" else None
    mask = read_image(small_set / "mask.png", encoding="linear").pixels
    write_image(folder / "mask.png", np.roll(mask, 30, axis=1), encoding="linear", bits=8)
    code, text = _fit_cli(["fit", str(folder)], capsys)
    assert code == 3 and "POOR FIT" in text


def test_a_flipped_light_axis_is_a_poor_fit(small_set, tmp_path, capsys):
    folder = tmp_path / "flipped"
    os.makedirs(folder)
    for name in os.listdir(small_set):
        os.link(small_set / name, folder / name) if name != "light_directions.txt" else None
    d = np.loadtxt(small_set / "light_directions.txt")
    np.savetxt(folder / "light_directions.txt", d * [1, -1, 1])
    code, text = _fit_cli(["fit", str(folder)], capsys)
    assert code == 3 and "POOR FIT" in text and "light directions' y looks flipped" in text


def test_a_fit_that_stops_early_on_flipped_lights_still_names_the_cause(small_set, tmp_path):
    """The diagnosis does not wait for the solver to converge: wrong lights are where it
    wanders. Two steps per round stop it early; the result says both."""
    from pbrfit.photos import fit_dataset

    folder = tmp_path / "flipped"
    os.makedirs(folder)
    for name in os.listdir(small_set):
        os.link(small_set / name, folder / name) if name != "light_directions.txt" else None
    np.savetxt(folder / "light_directions.txt", np.loadtxt(small_set / "light_directions.txt") * [1, -1, 1])
    r = fit_dataset(load_dataset(folder), model="metallic", max_steps=2, refine=False)
    assert not r.converged and r.status == "not converged"
    assert "light directions' y looks flipped" in r.poor_fit


def test_a_subsample_keeps_the_highlights(photo_set):
    """--max-samples: a tenth of the pixels, the brightest kept, the rest a weighted grid."""
    truth, target, _, r = photo_set
    from pbrfit.photos import fit_dataset
    sub = fit_dataset(load_dataset(target), holdout=0.5, max_samples=r["samples"] // 10)
    assert sub.samples <= r["samples"] // 10 + N_LIGHTS
    assert abs(sub.material.roughness - SHINY_PLASTIC.roughness) < 0.01
    assert sub.holdout["relative_rms"] <= 1.1 * noise_floor(truth, sub.holdout["test_images"])


def test_light_intensities_in_other_units_leave_the_material_as_it_is(tmp_path):
    """light_intensities.txt given in units 64 times smaller (a unit slip: the images then read
    64 times brighter than the lights explain): only the exposure changes, 64 times. Before the
    start scaled k F0 down before taking kD = 1 - F0, this set ended on the roughness bound
    with an exposure of 2e7 (the start's F0 exceeded 1 and sent the diffuse colour to its bound)."""
    from pbrfit.photos import fit_dataset
    simulate_photos(tmp_path, n_lights=32, size=72, radius_px=26.0, seed=4)
    first = fit_dataset(load_dataset(tmp_path), model="metallic", holdout=0.5)
    path = tmp_path / "light_intensities.txt"
    rows = np.loadtxt(path) / 64.0
    path.write_text("".join(" ".join(f"{v:.9g}" for v in row) + "\n" for row in rows))
    slipped = fit_dataset(load_dataset(tmp_path), model="metallic", holdout=0.5)
    assert slipped.converged and abs(slipped.material.roughness - SHINY_PLASTIC.roughness) < 0.01
    np.testing.assert_allclose(slipped.material.albedo, first.material.albedo, rtol=0.01)
    assert slipped.exposure == pytest.approx(64 * first.exposure, rel=0.01)


def _cropped(source, folder, columns):
    """A copy of the DiLiGenT set ``source`` with the first ``columns`` of every image and of its mask cut off."""
    os.makedirs(folder)
    for name in os.listdir(source):
        if name.endswith(".png"):
            image = read_image(source / name, encoding="linear")
            write_image(folder / name, image.pixels[:, columns:], encoding="linear",
                        bits=8 if name == "mask.png" else 16)
        elif name.endswith(".txt"):
            os.link(source / name, folder / name)
    return folder


def test_a_sphere_cut_by_the_image_border_is_found_from_the_rest_of_its_rim(small_set, tmp_path, capsys):
    """The sphere (radius 26 px, centre 39.3 px from the left) with its first 30 columns cut off
    (222 degrees of its rim left in the image): the mask's pixels on the image border were taken
    for its rim, so the circle came out 3.2 px off and of radius 23.2, and the fit was poor (exit
    3, albedo (1.00, 0.34, 0.15) for (0.62, 0.21, 0.09), roughness 0.46 for 0.3, blamed on "light
    from elsewhere"). The border is left out of the rim: the circle is within 0.2 px and the
    material is recovered. With the centre outside the image (123 degrees of rim) it is refused."""
    from pbrfit.photos import fit_circle
    truth = json.loads((small_set / "truth.json").read_text())
    (cx, cy), radius = truth["center_px"], truth["radius_px"]
    folder = _cropped(small_set, tmp_path / "cut", 30)
    mask = read_image(folder / "mask.png", encoding="linear").pixels[..., 0] > 0.5
    circle = fit_circle(mask)
    assert np.abs(np.subtract(circle, [cx - 30, cy, radius])).max() < 0.2, circle
    code, text = _fit_cli(["fit", str(folder), "--json", str(tmp_path / "r.json")], capsys)
    r = json.loads((tmp_path / "r.json").read_text())
    assert code == 0 and r["status"] == "converged", text
    np.testing.assert_allclose(r["albedo"], truth["material"]["albedo"], atol=0.005)
    assert abs(r["roughness"] - truth["material"]["roughness"]) < 0.005
    assert np.abs(np.subtract(r["sphere_px"], [cx - 30, cy, radius])).max() < 0.05
    # the centre 12.7 px outside the image: a rim of 123 degrees, too little to find the circle from
    folder = _cropped(small_set, tmp_path / "sliver", 52)
    code, text = _fit_cli(["fit", str(folder)], capsys)
    assert code == 2 and text.strip().endswith(
        "the mask's sphere is cut by the image border and too little of its rim is left in the image to find its "
        "circle; frame more of the sphere, or give the sphere in pixels (a dataset JSON's \"sphere\": "
        "{\"center_px\", \"radius_px\"})"), text


def test_an_inverted_mask_is_refused(small_set, tmp_path, capsys):
    """A mask drawn the wrong way round (the sphere black, the rest white) touches the image
    border everywhere. Taking the border for rim, the code before fitted a circle about the
    frame and a poor fit blamed on the exposure (exit 3: "2.03 times brighter"); with the border
    left out of the rim its circle is the sphere's, and the few rim pixels the mask leaves on
    the sphere fitted a material with exit 0 (368 pixels, roughness 0.57, on the reviewer's
    40 px set). It is refused, saying it looks inverted."""
    folder = tmp_path / "inverted"
    os.makedirs(folder)
    for name in os.listdir(small_set):
        os.link(small_set / name, folder / name) if name != "mask.png" else None
    mask = read_image(small_set / "mask.png", encoding="linear").pixels
    write_image(folder / "mask.png", 1.0 - mask, encoding="linear", bits=8)
    code, text = _fit_cli(["fit", str(folder)], capsys)
    assert code == 2 and re.fullmatch(r"pbrfit: error: the mask is white around its circle, not in it \(\d+ % of its "
                                      r"pixels are outside it\): is it inverted\? draw the sphere white and the rest "
                                      r"black", text.strip()), text
