"""Scene files, the camera and light conventions, and the sphere's pixels."""

import json

import numpy as np
import pytest
from conftest import write_json

from pbrfit import Material, Scene, default_scene, load_scene, render
from pbrfit.geometry import pixel_geometry


def test_default_scene_is_documented_shape():
    scene = default_scene()
    assert scene.shape == (256, 256)
    assert scene.sphere.center == (0.0, 0.0, 0.0) and scene.sphere.radius == 1.0
    assert [l.type for l in scene.lights] == ["point"] * 3


def test_default_scene_puts_every_highlight_on_the_visible_hemisphere():
    # The mirror normal of each light, h = normalize(v + l) seen from the sphere's centre,
    # faces the camera; a near-mirror render has one bright peak near each of them.
    scene = default_scene(128)
    geom = pixel_geometry(scene)
    img = render(Material.metallic_workflow((1, 1, 1), 1.0, 0.15), scene).sum(-1)
    for light in scene.lights:
        l = np.array(light.position) / np.linalg.norm(light.position)
        h = (l + [0, 0, 1]) / np.linalg.norm(l + [0, 0, 1])
        assert h[2] > 0.5
        near = geom.mask & (np.linalg.norm(geom.normal - h, axis=-1) < 0.1)
        far = geom.mask & (np.linalg.norm(geom.normal - h, axis=-1) > 0.5)
        assert img[near].max() > 20 * np.median(img[far])


def test_image_axes_and_pixel_centres():
    scene = default_scene(4)
    geom = pixel_geometry(scene)
    # pixel centres at (i + 0.5) / width across [-1, 1]; row 0 is the top (y = +extent)
    assert np.allclose(geom.normal[1, 2, :2], [0.25, 0.25], atol=1e-7)
    assert np.allclose(geom.normal[2, 1, :2], [-0.25, -0.25], atol=1e-7)
    assert geom.mask.sum() == 12  # the four corners lie outside the unit circle


def test_non_square_image_extends_the_longer_axis():
    scene = default_scene(128, 64)
    geom = pixel_geometry(scene)
    x = geom.position[..., 0][geom.mask]
    y = geom.position[..., 1][geom.mask]
    # the sphere spans the full height and half the width, centred
    assert geom.mask[:, :32].sum() == 0 and geom.mask[:, 96:].sum() == 0
    assert np.isclose(x.mean(), 0, atol=1e-6) and np.isclose(y.mean(), 0, atol=1e-6)


def test_directional_light_points_towards_the_light():
    scene = Scene.from_dict({"lights": [{"type": "directional", "direction": [0, 1, 0.2],
                                         "irradiance": 1.0}], "camera": {"width": 32}})
    img = render(Material.metallic_workflow((0.5, 0.5, 0.5), 0.0, 1.0), scene).sum(-1)
    assert img[:16].sum() > 10 * img[16:].sum()  # lit from above: the top rows are bright


def test_point_light_falls_off_with_distance_squared():
    base = {"camera": {"width": 16}, "lights": [{"type": "point", "position": [0, 0, 3], "intensity": 9.0}]}
    far = json.loads(json.dumps(base))
    far["lights"][0].update(position=[0, 0, 5], intensity=9.0 * 16 / 4)  # distance to the pole 2 -> 4
    m = Material.metallic_workflow((0.5, 0.5, 0.5), 0.0, 1.0)
    a, b = render(m, Scene.from_dict(base)), render(m, Scene.from_dict(far))
    assert np.allclose(a[7:9, 7:9], b[7:9, 7:9], rtol=0.02)  # same irradiance at the pole


def test_exposure_scales_the_recorded_radiance():
    m = Material.from_table("copper", 0.4)
    plain = render(m, default_scene(32))
    data = default_scene(32).to_dict()
    data["camera"]["exposure"] = -3
    assert np.allclose(render(m, Scene.from_dict(data)), plain / 8, rtol=1e-5, atol=1e-8)


def test_scene_round_trips_through_json(tmp_path):
    scene = default_scene(96, 80)
    path = write_json(tmp_path / "s.json", scene.to_dict())
    assert load_scene(path) == scene


# Invalid scene files (every field missing, mistyped, out of range, duplicated) and their exact
# messages: test_catalogue.py.


def test_the_incidence_of_many_views_at_once_is_each_views_own():
    """pbrfit.geometry.incidence_views (one program for a dataset's views) gives what
    incidence gives view by view: at every point or at each view's own rows, with views whose
    lights differ in kind (an LED beside plain lights: the others get its isotropic defaults) and
    a pinhole camera's view directions. Float32 on both sides; 1e-6 of values at most ~1
    (radiance relative) is rounding."""
    from pbrfit.geometry import incidence, incidence_views, light_arrays, stacked_lights
    from pbrfit.scene import Light

    scene = Scene.from_dict({"camera": {"width": 24, "projection": "perspective", "position": [0, 0, 5], "fov": 30},
                             "lights": [{"type": "point", "position": [1, 2, 4], "intensity": 10.0}]})
    geom = pixel_geometry(scene)
    idx = np.flatnonzero(geom.mask)
    normal, position, view = (x.reshape(-1, 3)[idx] for x in (geom.normal, geom.position, geom.view))
    point = dict(type="point", intensity=12.0)
    sun = dict(type="directional", irradiance=2.0)
    per_view = [(Light(position=(1.0, 2.0, 4.0), **point), Light(direction=(0.0, 0.6, 0.8), **sun)),
                (Light(position=(-2.0, 0.5, 3.0), axis=(0.447, 0.0, -0.894), falloff=2.0, **point),
                 Light(position=(0.0, -2.0, 3.0), **point)),
                (Light(direction=(0.6, 0.0, 0.8), **sun), Light(direction=(0.0, 0.0, 1.0), **sun))]
    lights = [light_arrays(Scene(scene.camera, scene.sphere, ls)) for ls in per_view]
    rng = np.random.default_rng(1)
    rows = [np.sort(rng.choice(len(idx), size, replace=False)) for size in (len(idx) // 2, 7, len(idx) // 3)]
    for chosen in (None, rows):
        together = incidence_views(normal, position, stacked_lights(lights), view, chosen)
        for v, la in enumerate(lights):
            r = np.arange(len(idx)) if chosen is None else chosen[v]
            alone = incidence(normal[r], position[r], la, view[r])
            for a, b in zip(together, alone):
                b = np.asarray(b)
                np.testing.assert_allclose(a[v, :len(r)], b, rtol=1e-6, atol=1e-6 * max(1.0, np.abs(b).max()))


def test_an_led_axis_of_any_length_renders_as_its_direction():
    """A light built by hand (here by ``dataclasses.replace``) may carry an LED axis that is not
    unit length; the concrete render takes its direction, as the traced render and
    ``Scene.from_dict`` do (the concrete one raised its length to the falloff: a peak of 3258
    where the image is 1.68)."""
    import dataclasses

    import jax

    from pbrfit import Material, Scene, render
    material = Material.metallic_workflow((0.8, 0.3, 0.2), 0.3, 0.5)
    scene = Scene.from_dict({"camera": {"width": 32, "height": 32}, "lights": [
        {"type": "point", "position": [1, 1, 3], "intensity": 20, "axis": [-1, -1, -3], "falloff": 4}]})
    longer = dataclasses.replace(scene, lights=(dataclasses.replace(scene.lights[0], axis=(-2.0, -2.0, -6.0)),))
    unit = render(material, scene)
    np.testing.assert_allclose(render(material, longer), unit, rtol=0, atol=1e-6 * unit.max())
    traced = np.asarray(jax.jit(lambda s: render(material, s))(longer))
    np.testing.assert_allclose(traced, unit, rtol=0, atol=1e-5 * unit.max())      # float32 geometry there


def test_scenes_built_by_hand_are_checked_by_name():
    """A scene built from its classes, not from a file: no lights, a camera of 0 pixels, a point
    light without its intensity are refused by name (a JAX shape error, ZeroDivisionError, and a
    TypeError inside render, before)."""
    from pbrfit import Camera, InputError, Light, Material, Scene, Sphere, render
    material = Material.from_table("gold", 0.3)
    with pytest.raises(InputError, match="the scene has no lights"):
        render(material, Scene(Camera(16, 16), Sphere(), ()))
    with pytest.raises(InputError, match="a camera's width is a whole number of pixels >= 1, got 0"):
        Camera(0, 32)
    with pytest.raises(InputError, match="a point light needs intensity="):
        Light("point", position=np.array([0.0, 0.0, 4.0]))


def test_the_scene_classes_check_concrete_values_as_a_scene_file_does():
    """``Light``, ``Sphere``, ``Camera`` and ``Scene`` built directly refuse what
    ``Scene.from_dict`` refuses, in the same words (a negative intensity rendered negative
    radiance, a radius of -1 a sphere, an extent of 0 a constant image, a light inside the
    sphere made fit blame lights "behind it or of zero power"); traced values pass unchecked."""
    import dataclasses

    import jax

    from pbrfit import Camera, InputError, Light, Sphere
    cases = [
        (lambda: Light("point", position=(2.0, 2.0, 4.0), intensity=-3.0),
         "a point light's intensity must be >= 0, got -3"),
        (lambda: Light("directional", direction=(0, 0, 1), irradiance=-1),
         "a directional light's irradiance must be >= 0"),
        (lambda: Light("point", (1, -1, 1), position=(2, 2, 4), intensity=1),
         "a point light's color must have no negative component, got [1, -1, 1]"),
        (lambda: Sphere(radius=-1.0), "the sphere's radius must be > 0, got -1"),
        (lambda: Camera(32, 32, extent=0.0), "a camera's extent must be > 0, got 0"),
        (lambda: Camera(32, 32, exposure=100.0), "a camera's exposure must be within [-64, 64] stops, got 100"),
        (lambda: Scene(Camera(32, 32), Sphere(), (Light("point", position=(0, 0, 0.5), intensity=3.0),)),
         "lights[0].position [0.0, 0.0, 0.5] is inside the sphere (distance 0.5 <= radius 1); move the light outside"),
    ]
    for call, message in cases:
        with pytest.raises(InputError) as info:
            call()
        assert message in str(info.value) and "\n" not in str(info.value), (message, str(info.value))
    # a scene file's messages are the same rules, named where the file holds the field
    with pytest.raises(InputError, match=r"^s\.json: lights\[0\]\.intensity must be >= 0, got -3$"):
        Scene.from_dict({"lights": [{"type": "point", "position": [2, 2, 4], "intensity": -3}]}, "s.json")
    # traced values (and JAX's rebuilds of a scene of gradients) are not checked
    scene = default_scene(16)
    grad = jax.grad(lambda r: render(Material.from_table("gold", 0.3), dataclasses.replace(
        scene, sphere=dataclasses.replace(scene.sphere, radius=r))).sum())(1.0)
    assert np.isfinite(float(grad))
    assert jax.tree_util.tree_map(lambda x: -1.0 * np.asarray(x), scene).sphere.radius == -1.0


def test_a_light_behind_the_sphere_is_a_warning_and_still_renders():
    """A light that reaches no point of the sphere the camera sees (a directional light along
    -z, a point light behind it) was accepted silently among others; it is an InputWarning naming
    it and the likely sign error, and the scene still renders; a light at the sphere's limb
    (the F82 reference's, 164 degrees off the view) is no warning."""
    import warnings

    from pbrfit import InputError, InputWarning, fit
    from pbrfit.reference import grazing_scene
    good = {"type": "point", "position": [2, 2, 4], "intensity": 16}
    for behind, where in [({"type": "directional", "direction": [0, 0, -1], "irradiance": 3},
                           "lights[1], the directional light towards [0, 0, -1]"),
                          ({"type": "point", "position": [0, 0, -4], "intensity": 3},
                           "lights[1], the point light at [0, 0, -4]")]:
        with pytest.warns(InputWarning) as record:
            scene = Scene.from_dict({"camera": {"width": 16, "height": 16}, "lights": [good, behind]})
        message = str(record[0].message)
        assert message.startswith(where) and "most likely a sign error; check the sign of its z" in message
        assert record[0].filename == __file__          # the user's line, not pbrfit's
        assert render(Material.from_table("gold", 0.3), scene).max() > 0
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        grazing_scene(16, thetas=(20, 45, 70, 164))
        # every light behind: no warning, a fit refuses it by its own message
        alone = Scene.from_dict({"camera": {"width": 16, "height": 16}, "lights": [behind]})
    with pytest.raises(InputError, match="the scene's lights reach no visible pixel of the sphere"):
        fit(render(Material.from_table("gold", 0.3), default_scene(16)), alone)
        default_scene(16)
