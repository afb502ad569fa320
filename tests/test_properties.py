"""Numerical robustness over random valid inputs: the renderer and the BRDF stay finite and
non-negative with finite gradients, the energy bounds of test_brdf.py hold for random draws,
and fits recover the truth under random lightings.

The budget follows test_fuzz.py: PBRFIT_FUZZ_EXAMPLES (default 150) examples for the cheap
properties, a tenth of it for the quadratures, and 5 fits (more only for a long run).
"""

import math
import os

import jax
import jax.numpy as jnp
import numpy as np
import pytest
from hypothesis import HealthCheck, Phase, given, settings
from hypothesis import strategies as st
from test_brdf import directional_albedo

from pbrfit import Material, Scene, fit, render
from pbrfit import brdf as B
from pbrfit.geometry import LightArrays
from pbrfit.shading import shade

EXAMPLES = int(os.environ.get("PBRFIT_FUZZ_EXAMPLES", "150"))
PROPS = settings(max_examples=EXAMPLES, deadline=None, suppress_health_check=[HealthCheck.too_slow])
QUADRATURES = settings(max_examples=max(10, EXAMPLES // 10), deadline=None)
FITS = settings(max_examples=max(5, EXAMPLES // 30), deadline=None)

unit = st.floats(0.0, 1.0)
rgb = st.tuples(unit, unit, unit)
# roughness 0 (alpha floored at ALPHA_MIN), tiny, ordinary and 1 all appear
roughness = st.one_of(st.sampled_from([0.0, 1e-4, math.sqrt(B.ALPHA_MIN), 1.0]), unit)

N_POINTS, N_LIGHTS = 24, 4


def _unit_vectors(rng, n):
    v = rng.normal(size=(n, 3))
    return v / np.linalg.norm(v, axis=-1, keepdims=True)


def _visible_points(rng):
    """Points of the unit sphere the camera sees (n_z >= 0), with the pole and the rim."""
    n = _unit_vectors(rng, N_POINTS)
    n[:, 2] = np.abs(n[:, 2])
    n[0] = [0.0, 0.0, 1.0]                        # the pole, facing the camera
    n[1] = [1.0, 0.0, 0.0]                        # the rim: n.v = 0
    n[2] = [0.0, -math.sqrt(1 - 1e-12), 1e-6]     # just inside the rim
    return n.astype(np.float32), n.astype(np.float32)   # the unit sphere at the origin: position = normal


@st.composite
def lights(draw):
    """N_LIGHTS lights anywhere valid: point lights outside the sphere (from just above its
    surface to far away, in front of or behind it), directional lights from any direction
    (grazing and from behind included), any non-negative power."""
    seed = draw(st.integers(0, 2**32 - 1))
    rng = np.random.default_rng(seed)
    direction = _unit_vectors(rng, N_LIGHTS)
    distance = np.array([draw(st.one_of(st.just(1.0 + 1e-4), st.floats(1.001, 100.0)))
                         for _ in range(N_LIGHTS)])
    is_point = np.array([draw(st.booleans()) for _ in range(N_LIGHTS)], np.float32)
    vector = np.where(is_point[:, None] > 0, direction * distance[:, None], direction)
    power = np.array([[draw(st.floats(0.0, 1e3))] * 3 for _ in range(N_LIGHTS)])
    power *= rng.uniform(0, 1, (N_LIGHTS, 3))       # coloured
    return LightArrays(vector.astype(np.float32), power.astype(np.float32), is_point), seed


@jax.jit
def _shade_and_grads(normal, position, la, f0, diffuse, r):
    out = {}
    for geometry in B.GEOMETRIES:
        def total(f0, diffuse, r):
            return jnp.sum(shade(normal, position, la, f0, diffuse, r, geometry))
        value = shade(normal, position, la, f0, diffuse, r, geometry)
        out[geometry] = (value, jax.grad(total, argnums=(0, 1, 2))(f0, diffuse, r))
    return out


@PROPS
@given(lights(), rgb, rgb, roughness)
def test_render_is_finite_non_negative_with_finite_gradients(light_draw, f0, diffuse, r):
    la, seed = light_draw
    normal, position = _visible_points(np.random.default_rng(seed + 1))
    results = _shade_and_grads(normal, position, la, jnp.asarray(f0, jnp.float32),
                               jnp.asarray(diffuse, jnp.float32), jnp.float32(r))
    for geometry, (value, grads) in results.items():
        value = np.asarray(value)
        assert value.shape == (N_POINTS, 3)
        assert np.all(np.isfinite(value)) and np.all(value >= 0), geometry
        for name, g in zip(("f0", "diffuse", "roughness"), grads):
            assert np.all(np.isfinite(np.asarray(g))), (geometry, name, g)


@jax.jit
def _brdf_and_grads(nv, nl, nh, hv, f0, diffuse, r):
    out = {}
    for geometry in B.GEOMETRIES:
        def total(f0, diffuse, r):
            return jnp.sum(B.f_r(nv, nl, nh, hv, f0, diffuse, r, geometry) * nl[:, None])
        out[geometry] = (B.f_r(nv, nl, nh, hv, f0, diffuse, r, geometry),
                         jax.grad(total, argnums=(0, 1, 2))(f0, diffuse, r))
    return out


@PROPS
@given(st.integers(0, 2**32 - 1), rgb, rgb, roughness)
def test_brdf_of_real_directions_is_finite_and_non_negative(seed, f0, diffuse, r):
    """test_brdf draws the four cosines independently; here they come from actual unit vectors
    n, v, l above the horizon (and on it), as the renderer computes them."""
    rng = np.random.default_rng(seed)
    n = np.tile([0.0, 0.0, 1.0], (64, 1))
    v, l = _unit_vectors(rng, 64), _unit_vectors(rng, 64)
    v[:, 2], l[:, 2] = np.abs(v[:, 2]), np.abs(l[:, 2])
    v[0], l[1] = [1, 0, 0], [1, 0, 0]            # a grazing view, a grazing light
    v[2], l[2] = [1, 0, 0], [-1, 0, 0]           # both on the horizon, opposite: v + l = 0
    h = v + l
    h /= np.maximum(np.linalg.norm(h, axis=-1, keepdims=True), 1e-12)
    dot = lambda a, b: np.clip(np.sum(a * b, -1), 0, 1).astype(np.float32)
    results = _brdf_and_grads(dot(n, v), dot(n, l), dot(n, h), dot(h, v), jnp.asarray(f0, jnp.float32),
                              jnp.asarray(diffuse, jnp.float32), jnp.float32(r))
    for geometry, (value, grads) in results.items():
        value = np.asarray(value)
        assert np.all(np.isfinite(value)) and np.all(value >= 0), geometry
        assert all(np.all(np.isfinite(np.asarray(g))) for g in grads), geometry


# --- the energy bounds of test_brdf.test_energy_conservation, at random draws --------------------

@QUADRATURES
@given(st.floats(0.1, 1.0), st.floats(0.1, 1.0), st.sampled_from(B.GEOMETRIES))
def test_specular_lobe_never_reflects_more_than_it_receives(r, view_cos, geometry):
    # white furnace: F0 = 1, no diffuse, any roughness and view the quadrature resolves
    albedo = directional_albedo(view_cos, [1.0] * 3, [0.0] * 3, r, geometry)
    assert np.all(albedo <= 1.0 + 3e-3) and np.all(albedo >= 0), (r, view_cos, albedo)


@QUADRATURES
@given(st.floats(0.1, 1.0), st.floats(0.7, 1.0), rgb, rgb, st.sampled_from(B.GEOMETRIES))
def test_whole_brdf_reflects_at_most_what_it_receives(r, view_cos, f0, diffuse, geometry):
    # within 45 degrees of the normal, where the lecture's kD = 1 - F keeps the sum below 1
    # (test_brdf.test_lecture_kd_is_not_energy_conserving_at_grazing_views shows it does not
    # at grazing views)
    albedo = directional_albedo(view_cos, list(f0), list(diffuse), r, geometry)
    assert np.all(albedo <= 1.0 + 3e-3) and np.all(albedo >= 0), (r, view_cos, f0, diffuse, albedo)


# --- fits under random lightings -----------------------------------------------------------------

MATERIALS = {"gold": Material.from_table("gold", 0.35),
             "plastic": Material.metallic_workflow((0.6, 0.3, 0.1), 0.0, 0.3)}


@st.composite
def frontal_lights(draw):
    """Three point lights on the camera's side, each within 60 degrees of the view axis, 3 to 8
    radii away, with 1 to 4 units of irradiance at the sphere's centre: a lighting that puts
    every highlight on the visible hemisphere."""
    out = []
    for _ in range(3):
        theta = math.radians(draw(st.floats(5.0, 60.0)))
        phi = draw(st.floats(0.0, 2 * math.pi))
        d = draw(st.floats(3.0, 8.0))
        out.append({"type": "point", "intensity": draw(st.floats(1.0, 4.0)) * d * d,
                    "position": [d * math.sin(theta) * math.cos(phi), d * math.sin(theta) * math.sin(phi),
                                 d * math.cos(theta)]})
    return out


@FITS
@given(st.sampled_from(sorted(MATERIALS)), frontal_lights())
def test_fits_recover_the_truth_under_random_lightings(small_scene, name, light_list):
    truth = MATERIALS[name]
    scene = Scene.from_dict({**small_scene.to_dict(), "lights": light_list})
    result = fit(render(truth, scene), scene, model="metallic")
    got = result.material
    assert result.converged, result.message
    assert np.allclose(got.albedo, truth.albedo, atol=2e-3), (got, light_list)
    assert got.metallic == pytest.approx(truth.metallic, abs=2e-3), (got, light_list)
    assert got.roughness == pytest.approx(truth.roughness, abs=2e-3), (got, light_list)
    assert np.allclose(got.f0, truth.f0, atol=2e-3), (got, light_list)


# From random starting points inside the box, the solver alone (Levenberg-Marquardt and the
# active set of bounds, without pbrfit's profile start) does not always reach the truth: the
# problem is not convex. Measured: from 16 random starts a red plastic reaches it 16 times, a
# half-metal 14 and gold at roughness 0.35 only 9 (F0 off by up to 1 otherwise), which is why
# fit() starts from the roughness profile. What does hold, and is tested: a solution whose
# cost is as low as the truth's *is* the truth (the minimum is unique), and the truth is among
# the solutions, so the best of several starts finds it.

@pytest.fixture(scope="module")
def plastic_problem(small_scene):

    import jax
    import jax.numpy as jnp

    from pbrfit.fitting import solve_bounded
    from pbrfit.geometry import incidence, light_arrays, pixel_geometry
    from pbrfit.shading import shading_terms

    truth = Material.metallic_workflow((0.8, 0.2, 0.1), 0.0, 0.5)
    image = render(truth, small_scene)
    geom = pixel_geometry(small_scene)
    idx = np.flatnonzero(geom.mask)
    target = image.reshape(-1, 3)[idx]
    inc = incidence(geom.normal.reshape(-1, 3)[idx], geom.position.reshape(-1, 3)[idx], light_arrays(small_scene))
    unit = float(target.mean())
    terms = shading_terms(inc)
    terms = terms.in_units(unit)
    one = (jnp.asarray(target.T / unit), jnp.ones(len(idx), jnp.float32), terms)
    return solve_bounded, truth, jax.tree_util.tree_map(lambda x: jnp.stack([x] * 4), one)


@settings(max_examples=max(5, EXAMPLES // 30), deadline=None,
          phases=(Phase.explicit, Phase.reuse, Phase.generate))
@given(st.lists(st.tuples(*[st.floats(0.05, 0.95)] * 4, st.floats(0.1, 0.95)), min_size=4, max_size=4))
def test_random_starts_reach_the_truth_or_a_worse_cost(plastic_problem, starts):
    solve_bounded, truth, batch = plastic_problem
    want = np.array([*truth.albedo, truth.metallic, truth.roughness])
    starts = np.asarray([want] + list(starts), np.float32)       # the truth's own cost as reference
    batch = jax.tree_util.tree_map(lambda x: jnp.concatenate([x, x[:1]]), batch)
    p, cost, _, _ = solve_bounded(starts, *batch, model="metallic", geometry="schlick-ggx",
                                              scale="none", max_steps=256, rtol=np.float32(1e-4),
                                              atol=np.float32(1e-5))
    floor = cost[0] + 1e-6 * float(np.sum(np.square(np.asarray(batch[0][0]))))
    for p_i, c_i in zip(p[1:], cost[1:]):
        if c_i <= floor:                  # as good a fit as the truth: then it is the truth
            assert np.abs(p_i - want).max() < 1e-3, (p_i, c_i, cost[0])
    assert np.abs(p[0] - want).max() < 1e-3       # and from the truth itself, the solver stays there
