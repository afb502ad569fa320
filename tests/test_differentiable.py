"""The renderer as a JAX function: materials and scenes are pytrees, and jit, grad, vmap and
jacfwd go through render() in every numeric field (issue: a differentiable API).

Gradients are checked against central finite differences in float64 (``jax.enable_x64``), where
a difference step of 1e-6 leaves an error near 1e-10 relative: the 1e-4 tolerance is loose
enough for any CPU's rounding and tight enough to catch a wrong chain rule (those are off by
tens of percent). The scene is deliberately asymmetric (sphere off centre, radius 0.9) so that
no pixel sits on the rim, where the image is discontinuous in the sphere's centre and radius.
"""

import dataclasses

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from pbrfit import Material, Scene, default_scene, render

SCENE = {"camera": {"width": 24, "height": 20, "extent": 1.1, "exposure": 0.3},
         "sphere": {"center": [0.013, -0.021, 0.0], "radius": 0.9},
         "lights": [{"type": "point", "position": [2.0, 1.5, 3.0], "color": [1.0, 0.9, 0.8], "intensity": 14.0},
                    {"type": "point", "position": [-2.5, 0.5, 2.5], "intensity": 9.0},
                    {"type": "directional", "direction": [0.3, -0.4, 0.87], "color": [0.7, 0.8, 1.0],
                     "irradiance": 1.7}]}


def _loss(material, scene):
    """A linear functional of the image (fixed random weights): smooth, and never flat."""
    weights = jax.random.uniform(jax.random.PRNGKey(0), (scene.camera.height, scene.camera.width, 3))
    return jnp.sum(weights * render(material, scene))


def _leaves_with_paths(tree):
    return jax.tree_util.tree_flatten_with_path(tree)[0]


def _check_gradient(material, scene, select):
    """Every leaf of (material, scene) that ``select(path)`` keeps: jax.grad against central
    differences."""
    loss = jax.jit(_loss)
    grads = jax.grad(_loss, argnums=(0, 1))(material, scene)
    flat, treedef = jax.tree_util.tree_flatten((material, scene))
    paths = [jax.tree_util.keystr(p) for p, _ in _leaves_with_paths((material, scene))]
    grad_flat = jax.tree_util.tree_leaves(grads)
    checked = []
    for i, path in enumerate(paths):
        if not select(path):
            continue
        eps = 1e-6
        up, down = list(flat), list(flat)
        up[i], down[i] = flat[i] + eps, flat[i] - eps
        fd = (loss(*jax.tree_util.tree_unflatten(treedef, up)) - loss(*jax.tree_util.tree_unflatten(treedef, down)))
        fd = float(fd) / (2 * eps)
        assert float(grad_flat[i]) == pytest.approx(fd, rel=1e-4, abs=1e-8), path
        checked.append(path)
    return checked


@pytest.fixture
def x64():
    with jax.enable_x64(True):
        yield


def test_gradients_of_every_material_field_match_finite_differences(x64):
    scene = Scene.from_dict(SCENE)
    metallic = Material.metallic_workflow((0.8, 0.35, 0.2), 0.6, 0.4)
    checked = _check_gradient(metallic, scene, lambda p: p.startswith("[0]"))
    assert {p.split(".")[1].split("[")[0] for p in checked} == {"albedo", "metallic", "roughness"}
    specular = Material.specular_workflow((0.05, 0.06, 0.07), (0.5, 0.2, 0.1), 0.3)
    checked = _check_gradient(specular, scene, lambda p: p.startswith("[0]"))
    assert {p.split(".")[1].split("[")[0] for p in checked} == {"specular_f0", "albedo", "roughness"}


def test_gradients_of_every_scene_field_match_finite_differences(x64):
    scene = Scene.from_dict(SCENE)
    material = Material.metallic_workflow((0.8, 0.35, 0.2), 0.6, 0.4)
    checked = _check_gradient(material, scene, lambda p: p.startswith("[1]"))
    fields = {p.rsplit(".", 1)[1].split("[")[0] for p in checked}
    assert fields == {"extent", "exposure", "center", "radius", "color", "position", "intensity", "direction",
                      "irradiance"}, fields


def test_vmap_over_materials_equals_the_loop():
    scene = default_scene(32)
    albedos = jnp.array([[1.0, 0.71, 0.29], [0.95, 0.64, 0.54], [0.6, 0.3, 0.1]])
    roughness = jnp.array([0.25, 0.4, 0.6])
    metallic = jnp.array([1.0, 1.0, 0.0])
    batch = jax.vmap(lambda a, m, r: render(Material.metallic_workflow(a, m, r), scene))(albedos, metallic, roughness)
    loop = np.stack([render(Material.metallic_workflow(np.asarray(a), float(m), float(r)), scene)
                     for a, m, r in zip(albedos, metallic, roughness)])
    # float32 both ways; the loop's geometry is computed in float64 first, so not bit for bit
    assert batch.shape == loop.shape == (3, 32, 32, 3)
    np.testing.assert_allclose(np.asarray(batch), loop, rtol=1e-5, atol=1e-5 * loop.max())
    # a batch of Material pytrees, stacked leaf by leaf, maps the same way
    materials = [Material.metallic_workflow(np.asarray(a), float(m), float(r))
                 for a, m, r in zip(albedos, metallic, roughness)]
    stacked = jax.tree_util.tree_map(lambda *xs: jnp.stack(xs), *materials)
    np.testing.assert_allclose(np.asarray(jax.vmap(lambda m: render(m, scene))(stacked)), loop,
                               rtol=1e-5, atol=1e-5 * loop.max())


def test_a_jitted_loss_compiles_once_for_twenty_new_values():
    scene = default_scene(32)
    target = render(Material.from_table("copper", 0.5), scene)
    traces = []

    @jax.jit
    def loss(roughness, position, exposure):
        traces.append(1)                       # runs once per trace, that is once per compilation
        lights = (dataclasses.replace(scene.lights[0], position=position), *scene.lights[1:])
        camera = dataclasses.replace(scene.camera, exposure=exposure)
        sc = dataclasses.replace(scene, camera=camera, lights=lights)
        m = Material.metallic_workflow(jnp.array([0.95, 0.64, 0.54]), 1.0, roughness)
        return jnp.mean((render(m, sc) - target) ** 2)

    values = [loss(jnp.float32(r), jnp.array([2.0, 2.0 + r, 4.0]), jnp.float32(r - 0.5))
              for r in np.linspace(0.2, 0.8, 20)]
    assert len(traces) == 1
    assert min(values) < max(values)           # the values did change
    # the truth is the minimum: a new value, the same program
    assert float(loss(jnp.float32(0.5), jnp.array(scene.lights[0].position), jnp.float32(0.0))) < 1e-10
    assert len(traces) == 1


def test_jacobian_of_the_image_in_a_light_position(x64):
    scene = Scene.from_dict(SCENE)
    material = Material.metallic_workflow((0.8, 0.35, 0.2), 0.6, 0.4)

    def image(position):
        lights = (dataclasses.replace(scene.lights[0], position=position), *scene.lights[1:])
        return render(material, dataclasses.replace(scene, lights=lights))

    p = jnp.asarray(scene.lights[0].position)
    jac = jax.jacfwd(image)(p)
    assert jac.shape == (20, 24, 3, 3)
    image = jax.jit(image)         # traced, so in float64 (a concrete render is float32)
    eps = 1e-6
    for axis in range(3):
        step = jnp.zeros(3).at[axis].set(eps)
        fd = (image(p + step) - image(p - step)) / (2 * eps)
        np.testing.assert_allclose(np.asarray(jac[..., axis]), np.asarray(fd), rtol=1e-4,
                                   atol=1e-6 * float(jnp.abs(fd).max()))


def test_the_traced_render_is_the_concrete_one():
    """render under jit against render: with the material traced, the same image to 1e-6 of
    its peak (the same geometry; the sum over lights in another order). With the scene traced
    too its geometry is computed in float32 rather than in float64 and rounded: 2.7e-6 relative
    at most, at gold's sharp highlight too (roughness 0.05; GGX's peak summed from the sine,
    pbrfit.brdf.ndf_ggx: from n.h it was 6.5e-5, 2.9e-5 on plastic at 0.2), so 2e-5."""
    for name, roughness in (("gold", 0.35), ("plastic_high", 0.2), ("gold", 0.05)):
        material, scene = Material.from_table(name, roughness), default_scene(48)
        concrete = render(material, scene)
        traced_material = jax.jit(lambda m: render(m, scene))(material)
        traced_all = jax.jit(render)(material, scene)
        assert isinstance(concrete, np.ndarray) and isinstance(traced_all, jax.Array)
        np.testing.assert_allclose(np.asarray(traced_material), concrete, rtol=0, atol=1e-6 * concrete.max())
        np.testing.assert_allclose(np.asarray(traced_all), concrete, rtol=2e-5, atol=1e-6 * concrete.max())


def test_materials_and_scenes_are_pytrees_with_static_shapes():
    material, scene = Material.from_table("gold", 0.35), default_scene(32)
    leaves = jax.tree_util.tree_leaves(material)
    assert leaves == [1.0, 0.71, 0.29, 0.35, 1.0]          # albedo, roughness, metallic; model is static
    treedef = jax.tree_util.tree_structure(scene)
    assert jax.tree_util.tree_structure(default_scene(32)) == treedef
    assert jax.tree_util.tree_structure(default_scene(64)) != treedef           # the size is static
    # construction checks concrete values with the usual messages, and takes tracers unchecked
    with pytest.raises(ValueError, match="roughness must be in"):
        Material.metallic_workflow((0.5, 0.5, 0.5), 0.0, 1.5)
    grad = jax.grad(lambda r: jnp.sum(render(Material.metallic_workflow((0.5, 0.5, 0.5), 0.0, r), scene)))(0.5)
    assert np.isfinite(float(grad)) and float(grad) != 0.0


def test_the_readme_inverse_rendering_snippet_recovers_material_and_light():
    """The README's "Inverse rendering from Python" block, run as written: the light's
    position to 1e-4 world units and the material to 1e-4 (noise-free; float32 LM)."""
    import re
    from pathlib import Path
    text = (Path(__file__).resolve().parents[1] / "README.md").read_text()
    block = re.search(r"### Inverse rendering from Python.*?```python\n(.*?)```", text, re.S).group(1)
    ns = {}
    exec(block, ns)
    value = ns["solution"].value
    np.testing.assert_allclose(np.asarray(value["light"]), ns["scene"].lights[0].position, atol=1e-4)
    np.testing.assert_allclose(np.asarray(jax.nn.sigmoid(value["u"])), [0.8, 0.35, 0.2, 0.5, 0.35], atol=1e-4)


def test_image_residuals_take_their_default_weights_from_a_traced_sphere():
    """``image_residuals`` of a scene whose sphere is traced (its radius here), with the default
    weights: they are the traced sphere's pixels (NumPy's mask of a tracer raised
    TracerArrayConversionError), :func:`pixel_weights` at the value traced: the loss and its
    gradient in the radius are those with those weights given (float32 rounding: 1e-5)."""
    from pbrfit.fitting import image_residuals, pixel_weights

    material, scene = Material.from_table("copper", 0.4), default_scene(32)
    image = render(material, dataclasses.replace(scene, sphere=dataclasses.replace(scene.sphere, radius=0.95)))

    def loss(radius, weight=None):
        traced = dataclasses.replace(scene, sphere=dataclasses.replace(scene.sphere, radius=radius))
        return jnp.sum(jnp.square(image_residuals(material, traced, image, weight)))

    radius, given = jnp.float32(scene.sphere.radius), pixel_weights(image, scene)
    assert float(jax.jit(loss)(radius)) == pytest.approx(float(loss(radius, given)), rel=1e-5)
    assert float(jax.grad(loss)(radius)) == pytest.approx(float(jax.grad(loss)(radius, given)), rel=1e-5)
    assert float(jax.grad(loss)(radius)) != 0.0


def test_values_made_before_jax_was_imported_are_pytrees():
    """pbrfit imported first, a material and a scene made, then JAX: ``jax.grad`` of a render in
    the material flattens it before any pbrfit function runs, and gets a Material of gradients
    (it raised "not a valid JAX type": the classes were registered by pbrfit's JAX modules only).
    A probe for JAX before its import (``importlib.util.find_spec``) does not disarm that, and
    JAX's own loader is its module's after it (its files read through it as ever). A new
    interpreter, so that JAX is not imported yet."""
    import subprocess
    import sys

    code = ("import importlib.util, pkgutil, sys, pbrfit\n"
            "m, s = pbrfit.Material.from_table('gold', 0.3), pbrfit.default_scene(16)\n"
            "assert 'jax' not in sys.modules and importlib.util.find_spec('jax') is not None\n"
            "import jax, jax.numpy as jnp\n"
            "assert pkgutil.get_data('jax', 'version.py')\n"
            "g = jax.grad(lambda mm: jnp.sum(pbrfit.render(mm, s)))(m)\n"
            "print(type(g).__name__, float(g.roughness) != 0)")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=300)
    assert out.stdout.split() == ["Material", "True"], out.stderr[-2000:]
