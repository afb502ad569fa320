"""Known normals (pbrfit.normals): normal maps read from EXR, PNG and DiLiGenT's .mat, and fits of
surfaces that are not spheres through them, from Python and the command line."""

import json
import os

import numpy as np
import pytest
import scipy.io

from pbrfit import InputError, Material, default_scene, fit, render, write_image
from pbrfit.cli import main
from pbrfit.geometry import pixel_geometry
from pbrfit.maps.objects import bumps
from pbrfit.normals import NormalMap, read_normals
from pbrfit.photos import fit_dataset, load_dataset

PLASTIC = Material.metallic_workflow((0.6, 0.25, 0.15), 0.0, 0.35)


def _angle_deg(a, b):
    return np.degrees(np.arccos(np.clip(np.sum(a * b, -1), -1, 1)))


@pytest.mark.parametrize("ext,bits,tol_deg", [("exr", None, 1e-3), ("png", 16, 0.01), ("png", 8, 0.9)])
def test_normal_maps_read_back_from_float_and_encoded_files(tmp_path, ext, bits, tol_deg):
    """Float files hold the vectors; PNGs hold n * 0.5 + 0.5 (8 bits: 1/255 per component, under
    a degree; 16 bits: hundredths of a degree). Zero pixels are no normal in either."""
    nm = bumps(32)
    stored = np.where(nm.valid[..., None], nm.normal, 0.0)
    path = str(tmp_path / f"n.{ext}")
    if ext == "exr":
        write_image(path, stored)
    else:
        write_image(path, np.where(nm.valid[..., None], stored * 0.5 + 0.5, 0.0), bits=bits, encoding="linear")
    back = read_normals(path, (32, 32))
    assert np.array_equal(back.valid, nm.valid)
    assert _angle_deg(back.normal, nm.normal)[nm.valid].max() < tol_deg


def test_a_normal_map_png_tagged_srgb_is_read_as_its_codes_without_a_warning(tmp_path, recwarn):
    """A texture tool tags most PNGs sRGB, a normal map's too, while its codes are n * 0.5 + 0.5:
    data, read as they are. It warned "records that it is sRGB ... but is read as linear, as
    asked; ... drop --encoding linear" though no encoding was asked for; now it is read silently,
    to the 8-bit codes' 0.9 degree."""
    from pbrfit.conventions import srgb_to_linear
    nm = bumps(32)
    codes = np.where(nm.valid[..., None], nm.normal * 0.5 + 0.5, 0.0)
    write_image(tmp_path / "n.png", np.asarray(srgb_to_linear(codes)), bits=8, encoding="srgb")  # codes as above
    back = read_normals(tmp_path / "n.png", (32, 32))
    assert not recwarn.list, [str(w.message) for w in recwarn.list]
    assert np.array_equal(back.valid, nm.valid) and _angle_deg(back.normal, nm.normal)[nm.valid].max() < 0.9


def test_diligent_mat_normals_and_bad_maps_are_named(tmp_path):
    nm = bumps(24)
    scipy.io.savemat(tmp_path / "Normal_gt.mat", {"Normal_gt": np.where(nm.valid[..., None], nm.normal, 0.0)})
    back = read_normals(tmp_path / "Normal_gt.mat")
    assert _angle_deg(back.normal, nm.normal)[nm.valid].max() < 1e-4
    scipy.io.savemat(tmp_path / "other.mat", {"a": np.zeros((4, 4, 3)), "b": np.ones((4, 4, 3))})
    with pytest.raises(InputError, match="no .height, width, 3. array named Normal_gt"):
        read_normals(tmp_path / "other.mat")
    encoded = np.where(nm.valid[..., None], nm.normal * 0.5 + 0.5, 0.0)      # in [0, 1]: mostly not unit
    write_image(tmp_path / "enc.exr", encoded)
    with pytest.raises(InputError, match="encoded n \\* 0.5 \\+ 0.5 map stored as float"):
        read_normals(tmp_path / "enc.exr")
    with pytest.raises(InputError, match="faces away from the camera"):
        NormalMap.from_array(np.tile([0.0, 0.0, -1.0], (4, 4, 1)))
    with pytest.raises(InputError, match="is 24x24 but the images are 32x32"):
        read_normals(tmp_path / "Normal_gt.mat", (32, 32))


def test_the_sphere_as_a_normal_map_fits_as_the_sphere(small_scene):
    """The sphere path is one source of normals among others: its own normals (and depths, for
    the default scene's point lights) as a map give the same fit."""
    geom = pixel_geometry(small_scene, np.float64)
    normals = np.where(geom.mask[..., None], geom.normal, 0.0)
    depth = np.where(geom.mask, geom.position[..., 2], 0.0)
    image = render(PLASTIC, small_scene)
    assert np.allclose(render(PLASTIC, small_scene, normals=normals, depth=depth), image, rtol=1e-5, atol=1e-6)
    a, b = fit(image, small_scene), fit(image, small_scene, normals=normals, depth=depth)
    assert b.converged
    assert np.allclose(a.material.albedo, b.material.albedo, atol=1e-5)
    assert b.material.roughness == pytest.approx(a.material.roughness, abs=1e-5)


def test_fit_an_image_of_bumps_through_normals_on_the_command_line(tmp_path):
    """``pbrfit fit IMAGE --normals FILE``: a height field under the default scene's point lights
    (surface at z = 0, the stated default) gives back its material to float32 rounding."""
    scene = default_scene(48)
    nm = bumps(48)
    write_image(tmp_path / "bumps.exr", render(PLASTIC, scene, normals=nm))
    write_image(tmp_path / "normals.exr", np.where(nm.valid[..., None], nm.normal, 0.0))
    (tmp_path / "scene.json").write_text(json.dumps(scene.to_dict()))
    out = tmp_path / "fit.json"
    code = main(["fit", str(tmp_path / "bumps.exr"), "--scene", str(tmp_path / "scene.json"), "--normals",
                 str(tmp_path / "normals.exr"), "--json", str(out)])
    assert code == 0
    result = json.loads(out.read_text())
    assert np.allclose(result["albedo"], PLASTIC.albedo, atol=2e-3)
    assert result["roughness"] == pytest.approx(0.35, abs=2e-3)
    assert main(["fit", str(tmp_path / "bumps.exr"), "--depth", str(tmp_path / "normals.exr")]) == 2


def test_a_diligent_folder_with_normal_gt_is_fitted_on_its_normals(tmp_path):
    """A DiLiGenT object folder: its Normal_gt.mat is picked up by itself, and the uniform fit
    on those normals gives the material back (24 lights, 1% noise: within 0.01)."""
    from pbrfit.maps.objects import simulate_object, uniform, write_diligent

    data, _ = simulate_object(bumps(40, seed=3), uniform(PLASTIC, 40), n_lights=24, noise=0.01, seed=5)
    write_diligent(data, tmp_path, normals="Normal_gt.mat")
    dataset = load_dataset(tmp_path)
    assert dataset.normals is not None and os.path.basename(dataset.normals.source) == "Normal_gt.mat"
    result = fit_dataset(dataset, model="metallic", scale="none")
    assert result.converged
    assert np.allclose(result.material.albedo, PLASTIC.albedo, atol=0.01)
    assert result.material.roughness == pytest.approx(0.35, abs=0.01)


def test_a_normal_map_of_the_other_green_convention_is_named(tmp_path):
    """A normal map written with DirectX's green (y down) where pbrfit's y points up makes the
    bright side move against the lights' y from image to image: the cause named it the lights'
    alone ("the light directions' y looks flipped"), sending the user to flip correct lights;
    with a normal map given it names the map's green too."""
    from pbrfit import read_image
    from pbrfit.maps.objects import simulate_object, uniform, write_diligent

    data, _ = simulate_object(bumps(40, seed=3), uniform(PLASTIC, 40), n_lights=24, noise=0.01, seed=5)
    write_diligent(data, tmp_path)
    n = read_image(tmp_path / "normals.exr").pixels * np.array([1.0, -1.0, 1.0], np.float32)
    write_image(tmp_path / "normals.exr", n, force=True)
    result = fit_dataset(load_dataset(tmp_path), model="metallic", scale="none")
    assert result.poor_fit is not None and "the bright side of the surface moves opposite to the lights' y (up)" \
        in result.poor_fit
    assert "the light directions' y or the normal map's looks flipped (a normal map's green: OpenGL's y up, " \
        "DirectX's y down)" in result.poor_fit


def test_fit_batch_takes_known_surfaces_as_fit_does():
    """fit_batch's results are fit's image by image, known normals included: one normal map
    for all images, or one per image (None: that image's sphere)."""
    from pbrfit import fit_batch
    scene = default_scene(32)
    nm = bumps(32)
    other = Material.metallic_workflow((0.2, 0.5, 0.7), 0.0, 0.5)
    images = [render(PLASTIC, scene, normals=nm), render(other, scene, normals=nm)]
    singles = [fit(image, scene, normals=nm) for image in images]
    for batch in (fit_batch(images, scene, normals=nm),
                  fit_batch(images + [render(PLASTIC, scene)], scene, normals=[nm, nm, None])):
        for got, single, truth in zip(batch, singles + [fit(render(PLASTIC, scene), scene)], (PLASTIC, other, PLASTIC)):
            assert got.converged and np.allclose(got.material.albedo, truth.albedo, atol=2e-3)
            assert np.allclose(got.material.albedo, single.material.albedo, atol=1e-4)
            assert got.material.roughness == pytest.approx(single.material.roughness, abs=1e-4)
            assert got.n_pixels == single.n_pixels
    with pytest.raises(InputError, match="fit_batch got 2 images but 3 normals; pass one normals map for all "
                                         "images or one per image"):
        fit_batch(images, scene, normals=[nm, nm, nm])
