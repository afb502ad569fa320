"""Real capture set-ups (issue: a pinhole camera, near point lights, ...): the pinhole camera's
rays, scenes and fits under perspective against Mitsuba 3's ``perspective`` sensor, and LED
point lights (``cos^falloff``) in scenes and in photograph sets.

Tolerances: ray geometry is float64 (1e-9); renders are float32 (1e-5 relative); against
Mitsuba, the bounds are the issue's (F0 within 0.03, alpha within 10 %), measured with margin
(F0 0.003, alpha 1.4 % at 48x48).
"""

import json

import numpy as np
import pytest

from pbrfit import InputError, Material, Scene, fit, render
from pbrfit.cli import main
from pbrfit.geometry import pixel_geometry
from pbrfit.synthetic import SHINY_PLASTIC, noise_floor, simulate_photos

LIGHTS = [{"type": "point", "position": [2, 2, 4], "intensity": 16},
          {"type": "point", "position": [-3, 0.5, 3], "intensity": 8},
          {"type": "point", "position": [0.5, -2.5, 3], "intensity": 6}]


def pinhole(size=48, **camera):
    """The issue's set-up: a pinhole at fov 40 degrees, 4 radii from the unit sphere."""
    return Scene.from_dict({"camera": {"projection": "perspective", "fov": 40, "position": [0, 0, 4],
                                       "width": size, **camera}, "lights": LIGHTS})


def test_pinhole_rays_meet_the_sphere_where_the_camera_sees_it():
    scene = pinhole(64, height=40, position=[0.7, -0.4, 3.5], target=[0.1, 0.05, 0.0])
    geom = pixel_geometry(scene, np.float64)
    cam = np.array(scene.camera.position)
    on = geom.mask
    p, n, v = geom.position[on], geom.normal[on], geom.view[on]
    np.testing.assert_allclose(np.linalg.norm(p, axis=-1), 1.0, atol=1e-9)            # on the sphere
    np.testing.assert_allclose(n, p, atol=1e-9)                                        # unit sphere at 0
    to_cam = (cam - p) / np.linalg.norm(cam - p, axis=-1, keepdims=True)
    np.testing.assert_allclose(v, to_cam, atol=1e-9)                                   # the ray, reversed
    assert np.all(np.sum(n * v, -1) > 0)                                               # the near side
    # the silhouette: the sphere subtends asin(R / D) from the camera, fov 40 along the 40 rows
    centre = pinhole(201)
    rows = pixel_geometry(centre).mask[100]
    radius_px = rows.sum() / 2
    assert radius_px == pytest.approx(np.tan(np.arcsin(1 / 4)) / np.tan(np.radians(20)) * 100.5, abs=1.0)
    # the view direction changes across the image; the orthographic one does not
    left, right = (pixel_geometry(centre).view[100, c] for c in (60, 140))
    assert np.degrees(np.arccos(np.dot(left, right))) > 10


def test_scenes_hold_a_pinhole_camera_and_leds_and_name_bad_ones():
    data = {"camera": {"projection": "perspective", "fov": 35.0, "position": [0, 1, 5], "target": [0, 0, 0],
                       "up": [0, 1, 0], "width": 32, "height": 24, "exposure": 0.5},
            "lights": [{"type": "point", "position": [1, 1, 3], "intensity": 9, "axis": [0, 0, -2], "falloff": 3}]}
    scene = Scene.from_dict(data)
    again = Scene.from_dict(json.loads(json.dumps(scene.to_dict())))
    assert again == scene and scene.lights[0].axis == (0.0, 0.0, -1.0)
    assert Scene.from_dict({"lights": LIGHTS}).to_dict()["camera"] == {"width": 256, "height": 256, "extent": 1.0,
                                                                      "exposure": 0.0}
    bad = [({"projection": "perspective"}, "missing field camera.fov"),
           ({"projection": "perspective", "fov": 180}, "camera.fov must be within (0, 180) degrees"),
           ({"projection": "perspective", "fov": 40, "extent": 2}, "camera.extent is the orthographic camera's"),
           ({"projection": "perspective", "fov": 40, "up": [0, 0, 1]}, "camera.up [0.0, 0.0, 1.0] is along"),
           ({"projection": "perspective", "fov": 40, "position": [0, 0, 0.5]}, "camera.position [0.0, 0.0, 0.5] "
                                                                              "is inside the sphere"),
           ({"projection": "fisheye"}, 'camera.projection must be "orthographic" or "perspective"')]
    for camera, message in bad:
        with pytest.raises(InputError, match=message.replace("(", r"\(").replace(")", r"\)").replace("[", r"\[")
                           .replace("]", r"\]").replace(".", r"\.")):
            Scene.from_dict({"camera": camera, "lights": LIGHTS})
    with pytest.raises(InputError, match=r"lights\[0\]\.falloff needs lights\[0\]\.axis"):
        Scene.from_dict({"lights": [{"type": "point", "position": [1, 1, 3], "intensity": 9, "falloff": 2}]})
    with pytest.raises(InputError, match=r"lights\[0\]\.falloff must be >= 0"):
        Scene.from_dict({"lights": [{"type": "point", "position": [1, 1, 3], "intensity": 9, "axis": [0, 0, -1],
                                     "falloff": -1}]})


def test_an_led_is_its_isotropic_light_times_cos_to_the_power_of_its_falloff():
    led = {"type": "point", "position": [1.5, 1.0, 2.5], "intensity": 12.0, "axis": [-0.3, -0.2, -1.0],
           "falloff": 3.5}
    iso = {k: v for k, v in led.items() if k not in ("axis", "falloff")}
    material = Material.metallic_workflow((0.7, 0.5, 0.3), 0.2, 0.4)
    a, b = (render(material, Scene.from_dict({"camera": {"width": 40}, "lights": [light]})) for light in (led, iso))
    geom = pixel_geometry(Scene.from_dict({"camera": {"width": 40}, "lights": [iso]}), np.float64)
    lit = geom.mask & (b.sum(-1) > 1e-3 * b.max())
    to_p = geom.position[lit] - np.array(led["position"])
    axis = np.array(led["axis"]) / np.linalg.norm(led["axis"])
    expected = np.clip(to_p @ axis / np.linalg.norm(to_p, axis=-1), 0, None) ** led["falloff"]
    np.testing.assert_allclose(a[lit] / b[lit], np.repeat(expected[:, None], 3, 1), rtol=2e-5)


def test_a_perspective_render_is_mitsubas():
    """Mitsuba 3's perspective sensor (fov_axis "smaller") and pbrfit's pinhole: the same image
    (box-filtered Mitsuba against supersample=4; measured 0.12 % summed absolute difference),
    on a non-square image whose rows and columns would show any flip."""
    from pbrfit.reference import mitsuba_render
    scene = pinhole(40, height=30, position=[0.3, 0.2, 4.0])
    bsdf = {"type": "roughconductor", "material": "Au", "alpha": 0.2, "distribution": "ggx"}
    import mitsuba as mi
    mi.set_variant("scalar_rgb")
    params = mi.traverse(mi.load_dict(bsdf))
    ours = render(Material.conductor(np.array(params["eta.value"]), np.array(params["k.value"]), 0.2 ** 0.5), scene,
                  geometry="smith-ggx", supersample=4)
    theirs = mitsuba_render(bsdf, scene, footprint="area")
    assert np.abs(theirs - ours).sum() / theirs.sum() < 0.005


@pytest.mark.parametrize("name", ["gold", "black dielectric"])
def test_perspective_fits_of_mitsuba_spheres_and_the_orthographic_misfit(name):
    """Gold at alpha 0.2 and a black dielectric (roughplastic, no diffuse, index 1.5), rendered
    by Mitsuba with a pinhole at fov 40 degrees 4 radii away, fitted with the pinhole scene:
    F0 within 0.03 and alpha within 10 % (measured 0.0024 / 1.4 % and 0.0008 / 1.3 %). The
    same image fitted as orthographic (the sphere's silhouette matched) is off: gold F0 by
    0.098 and alpha 8.7 %, the dielectric's alpha 16 %, each with 20x the residual."""
    import mitsuba as mi

    from pbrfit.brdf import f0_from_conductor
    from pbrfit.reference import mitsuba_render
    mi.set_variant("scalar_rgb")
    if name == "gold":
        bsdf = {"type": "roughconductor", "material": "Au", "alpha": 0.2, "distribution": "ggx"}
        params = mi.traverse(mi.load_dict(bsdf))
        f0 = np.asarray(f0_from_conductor(np.array(params["eta.value"]), np.array(params["k.value"])))
    else:
        bsdf = {"type": "roughplastic", "diffuse_reflectance": {"type": "rgb", "value": [0, 0, 0]}, "int_ior": 1.5,
                "alpha": 0.2, "distribution": "ggx", "nonlinear": False}
        f0 = np.full(3, 0.04)
    scene = pinhole(48)
    image = mitsuba_render(bsdf, scene, footprint="area")
    r = fit(image, scene, model="specular", geometry="smith-ggx")
    assert r.converged
    assert np.abs(np.subtract(r.f0, f0)).max() < 0.03
    assert r.alpha == pytest.approx(0.2, rel=0.10)
    extent = np.tan(np.radians(20)) / np.tan(np.arcsin(1 / 4))         # the same silhouette
    ortho = fit(image, Scene.from_dict({"camera": {"width": 48, "extent": float(extent)}, "lights": LIGHTS}),
                model="specular", geometry="smith-ggx")
    assert ortho.rms > 10 * r.rms
    assert abs(ortho.alpha / 0.2 - 1) > 3 * abs(r.alpha / 0.2 - 1)


def test_the_pinhole_render_is_differentiable_in_the_camera():
    """Traced and concrete renders agree (float32), and d(image)/d(fov, position) is finite
    differences' (float64)."""
    import jax
    import jax.numpy as jnp
    scene = pinhole(20, height=16, position=[0.2, 0.1, 4.0])
    material = Material.metallic_workflow((0.8, 0.6, 0.3), 0.7, 0.5)
    traced = jax.jit(render)(material, scene)
    np.testing.assert_allclose(np.asarray(traced), render(material, scene), rtol=1e-4, atol=1e-5)
    with jax.enable_x64(True):
        weights = jax.random.uniform(jax.random.PRNGKey(1), (16, 20, 3), jnp.float64)

        def loss(fov, x):
            cam = scene.camera.__class__(**{**scene.camera.__dict__, "fov": fov,
                                            "position": (x, scene.camera.position[1], scene.camera.position[2])})
            return jnp.sum(weights * render(material, Scene(cam, scene.sphere, scene.lights)))

        g = jax.grad(loss, argnums=(0, 1))(jnp.float64(40.0), jnp.float64(0.2))
        at = jax.jit(loss)                      # traced in float64, as the gradient is
        eps = 1e-6
        fd = [(at(40.0 + eps, 0.2) - at(40.0 - eps, 0.2)) / (2 * eps),
              (at(40.0, 0.2 + eps) - at(40.0, 0.2 - eps)) / (2 * eps)]
    for got, want in zip(g, fd):
        assert float(got) == pytest.approx(float(want), rel=1e-4)


@pytest.fixture(scope="module", params=["diligent", "json"])
def near_set(request, tmp_path_factory):
    folder = tmp_path_factory.mktemp(f"near-{request.param}")
    truth = simulate_photos(folder, layout=request.param, n_lights=32, size=72, radius_px=26.0, seed=4, near=4.0)
    return truth, folder / "dataset.json" if request.param == "json" else folder


def test_near_led_photo_sets_are_recovered_as_directional_ones_are(near_set, capsys):
    """LEDs 4 radii from the sphere (cos^2 fall-off, aimed 10 degrees off it), given by their
    positions and axes: the material within the bounds the directional sets meet
    (test_photographs: roughness within 0.01, F0 over diffuse within 5 %) and held-out images
    at the noise floor; read as directional lights (the directions from the sphere to the
    LEDs), the same images are predicted several times worse."""
    truth, target = near_set
    out = target.parent / "near.json" if target.suffix else target / "near.json"
    assert main(["fit", str(target), "--holdout", "0.5", "--json", str(out)]) == 0
    r = json.loads(out.read_text())
    assert abs(r["roughness"] - SHINY_PLASTIC.roughness) < 0.01
    ratio = np.divide(r["f0"], r["diffuse"]) / np.divide(SHINY_PLASTIC.f0, SHINY_PLASTIC.diffuse)
    assert np.all(np.abs(ratio - 1) < 0.05), ratio
    floor = noise_floor(truth, r["holdout"]["test_images"])
    assert r["holdout"]["relative_rms"] <= 1.05 * floor
    if target.suffix:       # the JSON set, its lights made directional
        data = json.loads(target.read_text())
        for im in data["images"]:
            light = im["lights"][0]
            d = np.subtract(light["position"], [3.3 / 26.0, 2.1 / 26.0, 0.0])
            im["lights"] = [{"type": "directional", "direction": list(d), "color": light["color"], "irradiance": 1.0}]
        far = target.parent / "as_directional.json"
        far.write_text(json.dumps(data))
        code = main(["fit", str(far), "--holdout", "0.5", "--json", str(far.with_suffix(".result.json"))])
        err = capsys.readouterr().err
        assert code in (0, 3), err
        wrong = json.loads(far.with_suffix(".result.json").read_text())
        assert wrong["holdout"]["relative_rms"] > 3 * r["holdout"]["relative_rms"]


def test_light_axes_need_light_positions(tmp_path, capsys):
    simulate_photos(tmp_path, layout="diligent", n_lights=4, size=32, radius_px=12)
    (tmp_path / "light_axes.txt").write_text("0 0 -1\n" * 4)
    assert main(["fit", str(tmp_path)]) == 2
    assert "has light_axes.txt but no light_positions.txt" in capsys.readouterr().err
    (tmp_path / "light_positions.txt").write_text("0 0 4\n0 0 4\nnan 0 4\n0 0 4\n")
    assert main(["fit", str(tmp_path)]) == 2
    assert "light_positions.txt, line 3: expected three finite numbers x y z" in capsys.readouterr().err


def test_a_dataset_seen_by_a_pinhole_with_its_sphere_in_world_units(tmp_path, capsys):
    """A dataset JSON's camera may be a pinhole (its size is the images'), the sphere then given
    in world units; a noise-free set of 12 directional lights comes back to float32 rounding.
    Without the sphere the mask's circle is no answer under perspective: refused by name."""
    from pbrfit import write_image
    from pbrfit.photos import fit_dataset, load_dataset
    from pbrfit.synthetic import light_directions
    camera = {"projection": "perspective", "fov": 40, "position": [0.3, 0.0, 4.0]}
    truth = Material.metallic_workflow((0.6, 0.3, 0.1), 0.0, 0.35)
    images = []
    for i, d in enumerate(light_directions(12)):
        scene = Scene.from_dict({"camera": {**camera, "width": 40},
                                 "lights": [{"type": "directional", "direction": d.tolist(), "irradiance": 1.0}]})
        write_image(tmp_path / f"{i}.exr", render(truth, scene))
        images.append({"file": f"{i}.exr", "lights": scene.to_dict()["lights"]})
    spec = {"images": images, "camera": camera, "sphere": {"center": [0, 0, 0], "radius": 1.0}}
    (tmp_path / "d.json").write_text(json.dumps(spec))
    r = fit_dataset(load_dataset(tmp_path / "d.json"), model="metallic", scale="none")
    assert r.converged and r.material.roughness == pytest.approx(0.35, abs=1e-3)
    np.testing.assert_allclose(r.material.albedo, truth.albedo, atol=2e-3)
    del spec["sphere"]
    (tmp_path / "d.json").write_text(json.dumps(spec))
    assert main(["fit", str(tmp_path / "d.json")]) == 2
    assert "a perspective camera needs the sphere in world units" in capsys.readouterr().err


def _turned(directions, degrees, rng):
    """Each unit direction turned by ``degrees`` about a random axis across it."""
    out = []
    for v in directions:
        axis = np.cross(v, rng.normal(size=3))
        axis /= np.linalg.norm(axis)
        t = np.radians(degrees)
        out.append(v * np.cos(t) + np.cross(axis, v) * np.sin(t))
    return np.array(out)


def test_refined_lights_come_back_from_five_degrees_off(tmp_path, capsys):
    """A 32-light DiLiGenT set whose light_directions.txt is 5 degrees off every true direction
    (random axes): ``--refine-lights`` brings the directions back to a median of 0.5 degree
    (measured 0.06; the sphere, found from the mask and first refined under the wrong lights,
    is solved again with them) and the material within the bounds the unperturbed sets meet
    (test_photographs); under the given lights the roughness is 0.03 off and the fit is named
    poor (exit 3). Each image's refined
    light, correction and standard errors are in the JSON and the report."""
    from pbrfit.synthetic import light_directions
    simulate_photos(tmp_path, n_lights=32, size=72, radius_px=26.0, seed=4)
    truth = light_directions(32)
    wrong = _turned(truth, 5.0, np.random.default_rng(1))
    (tmp_path / "light_directions.txt").write_text("".join(" ".join(f"{x:.6f}" for x in row) + "\n" for row in wrong))
    out = tmp_path / "r.json"
    assert main(["fit", str(tmp_path), "--model", "metallic", "--refine-lights", "--json", str(out),
                 "--lights-plot", str(tmp_path / "lights.png")]) == 0
    report = capsys.readouterr().out
    from pbrfit import read_image
    assert read_image(tmp_path / "lights.png").shape[1] > 600          # the figure of the lights
    assert "light moved" in report and "power x" in report
    r = json.loads(out.read_text())
    lights = {im["file"]: im["light"] for im in r["images"]}
    got = np.array([lights[f"{i:03d}.png"]["direction"] for i in range(32)])
    np.testing.assert_allclose(np.linalg.norm(got, axis=1), 1.0, atol=1e-6)
    error = np.degrees(np.arccos(np.clip(np.sum(got * truth, 1), -1, 1)))
    assert np.median(error) < 0.5, np.median(error)
    corrections = np.array([lights[f"{i:03d}.png"]["correction_deg"] for i in range(32)])
    assert np.median(np.abs(corrections - 5.0)) < 0.5
    assert all(0 < lt["stderr"]["direction_deg"] < 1 and lt["stderr"]["power"] > 0 for lt in lights.values())
    assert np.exp(np.mean(np.log([lt["power"] for lt in lights.values()]))) == pytest.approx(1.0, abs=1e-4)  # gauge
    assert abs(r["roughness"] - SHINY_PLASTIC.roughness) < 0.01
    np.testing.assert_allclose(r["albedo"], SHINY_PLASTIC.albedo, rtol=0.05)
    given = tmp_path / "given.json"
    assert main(["fit", str(tmp_path), "--model", "metallic", "--json", str(given)]) == 3    # a poor fit
    assert abs(json.loads(given.read_text())["roughness"] - SHINY_PLASTIC.roughness) > 0.02


def test_refine_lights_refuses_what_it_does_not_model(tmp_path, capsys):
    image = tmp_path / "x.exr"
    from pbrfit import write_image
    write_image(image, np.zeros((16, 16, 3), np.float32))
    assert main(["fit", str(image), "--refine-lights"]) == 2
    assert "--refine-lights refines a dataset's lights" in capsys.readouterr().err
    assert main(["fit", str(image), "--lights-plot", str(tmp_path / "l.png")]) == 2
    assert "--lights-plot draws the lights --refine-lights found; add --refine-lights" in capsys.readouterr().err
    simulate_photos(tmp_path / "two", layout="json", n_lights=4, size=32, radius_px=12)
    spec = json.loads((tmp_path / "two" / "dataset.json").read_text())
    spec["images"][2]["lights"] *= 2
    (tmp_path / "two" / "dataset.json").write_text(json.dumps(spec))
    assert main(["fit", str(tmp_path / "two" / "dataset.json"), "--refine-lights"]) == 2
    assert "--refine-lights refines one light per image; view002.png has 2" in capsys.readouterr().err


def test_refined_leds_come_back_from_five_degrees_off(tmp_path):
    """Near LEDs (4 radii away, cos^2, positions given): each position turned 5 degrees about
    the sphere's centre (random axes). ``--refine-lights`` turns each LED back about the centre
    at its given distance, keeping its axis: the directions to a median of 0.5 degree (the
    issue's bound for directional lights; measured 0.05, largest 0.11) and the material to the bounds the
    unperturbed near sets meet (test_near_led_photo_sets_are_recovered_as_directional_ones_are)."""
    from pbrfit.photos import fit_refining_lights, load_dataset
    truth_set = simulate_photos(tmp_path, layout="json", n_lights=24, size=64, radius_px=24.0, seed=3, near=4.0)
    assert truth_set["near"] == 4.0
    spec = json.loads((tmp_path / "dataset.json").read_text())
    centre = np.array([3.3 / 24.0, 2.1 / 24.0, 0.0])
    true_pos = np.array([im["lights"][0]["position"] for im in spec["images"]])
    to = true_pos - centre
    dist = np.linalg.norm(to, axis=1, keepdims=True)
    wrong = centre + dist * _turned(to / dist, 5.0, np.random.default_rng(2))
    for im, p in zip(spec["images"], wrong):
        im["lights"][0]["position"] = p.tolist()
    (tmp_path / "wrong.json").write_text(json.dumps(spec))
    r = fit_refining_lights(load_dataset(tmp_path / "wrong.json"), model="metallic")
    got = np.array([im["light"]["position"] for im in r.images])
    turned = np.degrees(np.arccos(np.clip(np.sum((got - centre) * to, 1) / (np.linalg.norm(got - centre, axis=1)
                                                                        * dist[:, 0]), -1, 1)))
    assert np.median(turned) < 0.5, np.median(turned)
    np.testing.assert_allclose(np.linalg.norm(got - centre, axis=1), dist[:, 0], rtol=0.02)   # the centre is found
    assert abs(r.material.roughness - SHINY_PLASTIC.roughness) < 0.01
    ratio = np.divide(r.material.f0, r.material.diffuse) / np.divide(SHINY_PLASTIC.f0, SHINY_PLASTIC.diffuse)
    assert np.all(np.abs(ratio - 1) < 0.05), ratio


def test_refined_lights_of_a_pinhole_dataset(tmp_path):
    """A dataset seen by a pinhole (fov 40, 4 radii, off the axis; the sphere in world units),
    16 directional lights each given 5 degrees off: refined with the pinhole's view directions
    to a median of 0.5 degree (measured 3e-5 degree, noise-free) and the material to 0.01
    (measured 2e-7)."""
    from pbrfit import write_image
    from pbrfit.photos import fit_refining_lights, load_dataset
    from pbrfit.synthetic import light_directions
    camera = {"projection": "perspective", "fov": 40, "position": [0.3, 0.0, 4.0]}
    truth = Material.metallic_workflow((0.6, 0.3, 0.1), 0.0, 0.35)
    dirs = light_directions(16)
    wrong = _turned(dirs, 5.0, np.random.default_rng(3))
    images = []
    for i, (d, w) in enumerate(zip(dirs, wrong)):
        scene = Scene.from_dict({"camera": {**camera, "width": 40},
                                 "lights": [{"type": "directional", "direction": d.tolist(), "irradiance": 1.0}]})
        write_image(tmp_path / f"{i}.exr", render(truth, scene))
        images.append({"file": f"{i}.exr", "lights": [{"type": "directional", "direction": w.tolist(),
                                                       "irradiance": 1.0}]})
    spec = {"images": images, "camera": camera, "sphere": {"center": [0, 0, 0], "radius": 1.0}}
    (tmp_path / "d.json").write_text(json.dumps(spec))
    r = fit_refining_lights(load_dataset(tmp_path / "d.json"), model="metallic", scale="none")
    got = np.array([im["light"]["direction"] for im in sorted(r.images, key=lambda im: int(im["file"][:-4]))])
    assert np.median(np.degrees(np.arccos(np.clip(np.sum(got * dirs, 1), -1, 1)))) < 0.5
    assert r.material.roughness == pytest.approx(0.35, abs=0.01)
    np.testing.assert_allclose(r.material.albedo, truth.albedo, atol=0.01)


def test_calibrate_lights_finds_clipped_chrome_highlights_within_a_third_of_a_degree(tmp_path, capsys):
    """8-bit sRGB chrome balls (roughness 0.1, the highlight's peak 200 times white: a clipped
    core and its glow, 24 lights): the area- and edge-weighted mean normal of the blob gives
    the lights to a median of 0.3 degree (measured 0.10; the centroid of the brightest pixels,
    the method before, 0.51), and each light's stated uncertainty (written as a comment the
    readers skip) is of the size of its error (median 0.24 against 0.10)."""
    from pbrfit.photos.layouts import read_directions
    from pbrfit.synthetic import simulate_chrome
    truth = np.array(simulate_chrome(tmp_path / "chrome", roughness=0.1, overexposure=200.0)["directions"])
    out = tmp_path / "lights.txt"
    assert main(["calibrate-lights", str(tmp_path / "chrome"), "--encoding", "srgb", "-o", str(out)]) == 0
    assert "+- " in capsys.readouterr().out
    text = out.read_text()
    assert text.startswith("# 000.png: +- ") and text.count("\n# ") == 23
    got = read_directions(str(out))
    error = np.degrees(np.arccos(np.clip(np.sum(got * truth, 1), -1, 1)))
    assert np.median(error) < 0.3, error
    stated = np.array([float(line.split("+- ")[1].split()[0]) for line in text.splitlines() if line.startswith("#")])
    assert 0.3 < np.median(stated) / np.median(error) < 5


def test_calibrate_lights_under_perspective(tmp_path, capsys):
    """A chrome ball 4 radii from a pinhole (fov 40, off the axis), 8-bit, clipped highlights
    (roughness 0.1, peak 200x white): with the intrinsics (``--focal-px``, ``--principal-px``)
    the directions are within 0.3 degree (median; measured 0.11 here, 0.12-0.21 over roughness
    0.05-0.15 and peaks of 50-1000x, 0.5 at roughness 0.05 and 50x, a blob of two pixels); read
    as orthographic, degrees off (measured 5.0: the view turns by up to 15 degrees across the
    ball). A ball cut by the image border is refused."""
    from pbrfit.photos.layouts import read_directions
    from pbrfit.synthetic import simulate_chrome
    truth = simulate_chrome(tmp_path / "chrome", roughness=0.1, overexposure=200.0, fov=40.0, distance=4.0)
    errors = {}
    for name, flags in (("pinhole", ["--focal-px", str(truth["focal_px"]), "--principal-px",
                                     ",".join(str(v) for v in truth["principal_px"])]), ("orthographic", [])):
        out = tmp_path / f"{name}.txt"
        assert main(["calibrate-lights", str(tmp_path / "chrome"), "--encoding", "srgb", "-o", str(out), *flags]) == 0
        got = read_directions(str(out))
        errors[name] = np.median(np.degrees(np.arccos(np.clip(np.sum(got * truth["directions"], 1), -1, 1))))
    assert errors["pinhole"] < 0.3 and errors["orthographic"] > 2.0, errors
    capsys.readouterr()
    assert main(["calibrate-lights", str(tmp_path / "chrome"), "--principal-px", "48,48", "-o",
                 str(tmp_path / "x.txt")]) == 2
    assert "--principal-px goes with --focal-px" in capsys.readouterr().err
    assert main(["calibrate-lights", str(tmp_path / "chrome"), "--focal-px", "-3", "-o", str(tmp_path / "x.txt")]) == 2
    assert "the focal length must be a positive number of pixels, got -3" in capsys.readouterr().err
    assert not (tmp_path / "x.txt").exists()
    cut = simulate_chrome(tmp_path / "cut", n_lights=2, size=48, fov=30.0)      # the ball fills the frame
    assert main(["calibrate-lights", str(tmp_path / "cut"), "--focal-px", str(cut["focal_px"]), "-o",
                 str(tmp_path / "x.txt")]) == 2
    assert "the mask's sphere touches the image border" in capsys.readouterr().err


def test_photographs_by_a_calibrated_pinhole_find_the_sphere_from_its_silhouette(tmp_path):
    """A dataset JSON with the camera's intrinsics only (focal_px, an off-centre principal_px)
    and a mask: the sphere, off the optical axis (an ellipse in the image), is found from the
    silhouette's cone (centre direction within 0.2 degree, R/D within 2 %; measured 0.06 and
    0.6 % for a 14-pixel radius) and the material fitted through the pinhole (roughness within
    0.01, albedo within 1 %); the same images read as orthographic give 4.7x the residual."""
    from pbrfit import write_image
    from pbrfit.photos import fit_dataset, load_dataset
    from pbrfit.photos.sphere import fit_cone
    from pbrfit.synthetic import light_directions
    width, height, focal, principal = 64, 48, 70.0, [30.5, 25.0]
    camera = {"projection": "perspective", "fov": float(np.degrees(2 * np.arctan(height / 2 / focal))),
              "position": [0, 0, 0], "target": [0, 0, -1], "up": [0, 1, 0], "width": width, "height": height,
              "principal_px": principal}
    sphere = {"center": [0.9, 0.35, -5.0], "radius": 1.0}
    truth = Material.metallic_workflow((0.6, 0.3, 0.1), 0.0, 0.35)
    mask = pixel_geometry(Scene.from_dict({"camera": camera, "sphere": sphere, "lights": LIGHTS})).mask
    c, ratio = fit_cone(mask, focal, principal)
    centre = np.array(sphere["center"])
    assert np.degrees(np.arccos(c @ centre / np.linalg.norm(centre))) < 0.2
    assert ratio == pytest.approx(1 / np.linalg.norm(centre), rel=0.02)
    images = []
    for i, d in enumerate(light_directions(12)):
        light = {"type": "directional", "direction": d.tolist(), "irradiance": 1.0}
        scene = Scene.from_dict({"camera": camera, "sphere": sphere, "lights": [light]})
        write_image(tmp_path / f"{i}.exr", render(truth, scene, supersample=4))
        images.append({"file": f"{i}.exr", "lights": [light]})
    write_image(tmp_path / "mask.png", mask.astype(np.float32), encoding="linear", bits=8)
    spec = {"images": images, "mask": "mask.png", "camera": {"focal_px": focal, "principal_px": principal}}
    (tmp_path / "d.json").write_text(json.dumps(spec))
    r = fit_dataset(load_dataset(tmp_path / "d.json"), model="metallic", scale="none")
    assert r.converged and abs(r.material.roughness - 0.35) < 0.01
    np.testing.assert_allclose(r.material.albedo, truth.albedo, rtol=0.01)
    del spec["camera"]
    (tmp_path / "o.json").write_text(json.dumps(spec))
    ortho = fit_dataset(load_dataset(tmp_path / "o.json"), model="metallic", scale="none")
    assert ortho.rms > 3 * r.rms


def test_refined_lights_under_white_balance_take_a_power_per_channel(tmp_path, capsys):
    """``--scale white-balance --refine-lights``: each light's power is RGB. A 16-light set
    whose light_intensities.txt overstates red by 5 % on every other image (directions 4
    degrees off): the refined red powers of those images come out 1/1.05 of the others'
    (measured 0.951), green unchanged, directions within 0.5 degree (median; measured 0.08)."""
    from pbrfit.synthetic import light_directions
    simulate_photos(tmp_path, n_lights=16, size=64, radius_px=24.0, seed=2, white_balance=(1.1, 1.0, 0.8))
    truth = light_directions(16)
    wrong = _turned(truth, 4.0, np.random.default_rng(0))
    (tmp_path / "light_directions.txt").write_text("".join(" ".join(f"{x:.6f}" for x in r) + "\n" for r in wrong))
    rows = np.loadtxt(tmp_path / "light_intensities.txt")
    rows[1::2, 0] *= 1.05
    (tmp_path / "light_intensities.txt").write_text("".join(" ".join(f"{x:.9g}" for x in r) + "\n" for r in rows))
    out = tmp_path / "r.json"
    assert main(["fit", str(tmp_path), "--model", "metallic", "--scale", "white-balance", "--refine-lights",
                 "--json", str(out)]) == 0
    assert "power x(" in capsys.readouterr().out
    images = sorted(json.loads(out.read_text())["images"], key=lambda im: im["file"])
    power = np.array([im["light"]["power"] for im in images])
    assert power.shape == (16, 3)
    assert power[1::2, 0].mean() / power[0::2, 0].mean() == pytest.approx(1 / 1.05, rel=0.01)
    assert power[1::2, 1].mean() / power[0::2, 1].mean() == pytest.approx(1.0, rel=0.01)
    got = np.array([im["light"]["direction"] for im in images])
    assert np.median(np.degrees(np.arccos(np.clip(np.sum(got * truth, 1), -1, 1)))) < 0.5


def test_a_held_out_figure_with_refined_lights_says_so_and_gives_the_given_lights_one(tmp_path, capsys):
    """With ``--refine-lights`` each held-out image's light is refined from its own pixels (the
    material held), so its held-out figure is not a prediction of the images as a plain fit's is:
    the report said nothing and the figure read as one. It now says how the lights were found and
    gives, beside it, the held-out figure under the given lights (the plain fit's, same split)."""
    from pbrfit.synthetic import light_directions
    simulate_photos(tmp_path, n_lights=12, size=64, radius_px=24.0, seed=2)
    wrong = _turned(light_directions(12), 3.0, np.random.default_rng(0))
    (tmp_path / "light_directions.txt").write_text("".join(" ".join(f"{x:.6f}" for x in row) + "\n" for row in wrong))
    argv = ["fit", str(tmp_path), "--model", "metallic", "--holdout", "0.25"]
    main([*argv, "--json", str(tmp_path / "plain.json")])
    capsys.readouterr()
    main([*argv, "--refine-lights", "--json", str(tmp_path / "refined.json")])
    report = capsys.readouterr().out
    plain, refined = (json.loads((tmp_path / f"{n}.json").read_text())["holdout"] for n in ("plain", "refined"))
    assert refined["test_images"] == plain["test_images"]
    assert refined["given_lights_relative_rms"] == pytest.approx(plain["relative_rms"], rel=1e-6)
    assert refined["relative_rms"] < plain["relative_rms"]
    line = next(x for x in report.splitlines() if x.strip().startswith("this fit"))
    assert "each held-out image's light refined from its own pixels" in line
    assert f"under the given lights {plain['relative_rms']:.4f}" in line
