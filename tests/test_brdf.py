"""The lecture's terms against hand-computed values, and the physics they must obey."""

import math

import jax
import jax.numpy as jnp
import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from pbrfit import brdf as B


def test_fresnel_schlick_hand_values():
    # F0 + (1 - F0)(1 - cos)^5 at cos = 0.5: 0.04 + 0.96 / 32 = 0.07
    assert np.allclose(B.fresnel_schlick(0.5, jnp.array([0.04, 0.5, 1.0])), [0.07, 0.515625, 1.0])
    # normal incidence gives F0, grazing incidence gives 1 ("at 90 degrees it's always white")
    assert np.allclose(B.fresnel_schlick(1.0, jnp.array([0.2, 0.3, 0.4])), [0.2, 0.3, 0.4])
    assert np.allclose(B.fresnel_schlick(0.0, jnp.array([0.2, 0.3, 0.4])), 1.0)


def test_f0_from_metallic_is_the_lectures_mix():
    albedo = jnp.array([1.0, 0.71, 0.29])
    assert np.allclose(B.f0_from_metallic(albedo, 0.0), 0.04)
    assert np.allclose(B.f0_from_metallic(albedo, 1.0), albedo)
    assert np.allclose(B.f0_from_metallic(albedo, 0.25), 0.75 * 0.04 + 0.25 * albedo)


def test_the_metallic_workflows_diffuse_is_one_formula_for_numpy_and_jax():
    """``albedo (1 - metallic)``: NumPy in, NumPy out (a material's report), and the same
    numbers as a Material's diffuse colour and the fit's parameter map."""
    from pbrfit import Material
    from pbrfit.fitting.options import PARAMETRISATIONS
    albedo = np.array([1.0, 0.71, 0.29])
    host = B.diffuse_from_metallic(albedo, np.float64(0.25))
    assert type(host) is np.ndarray
    np.testing.assert_array_equal(host, 0.75 * albedo)
    assert Material.metallic_workflow(albedo, 0.25, 0.3).diffuse == tuple(0.75 * albedo)
    f0, diffuse, _ = PARAMETRISATIONS["metallic"].shading(jnp.array([*albedo, 0.25, 0.3], jnp.float32))
    np.testing.assert_allclose(diffuse, host, rtol=1e-7)
    np.testing.assert_allclose(f0, B.f0_from_metallic(albedo, np.float64(0.25)), rtol=1e-7)


def test_a_material_built_directly_is_checked_as_the_factories_check():
    """``Material(...)`` itself refuses what ``Material.metallic_workflow`` & co. refuse, with
    one-line messages: a negative roughness and a model's typo rendered before, and a metallic
    material without ``metallic`` rendered as a "float32 overflow" of the lights (issue:
    constructors)."""
    from pbrfit import InputError, Material
    cases = [
        (lambda: Material("metallic", (0.5, 0.5, 0.5), -0.3, metallic=0.0), "roughness must be in [0, 1], got -0.3"),
        (lambda: Material("metalic", (0.5, 0.5, 0.5), 0.3, metallic=0.0),
         "unknown model 'metalic'; choose one of metallic, specular"),
        (lambda: Material("metallic", (0.5, 0.5, 0.5), 0.3),
         "a metallic-workflow Material needs metallic=... (it was left out: None); pass it by keyword, or build "
         "it with Material.metallic_workflow(albedo, metallic, roughness)"),
        (lambda: Material("metallic", (0.5, 0.5, 0.5), 0.3, metallic=1.2), "metallic must be in [0, 1], got 1.2"),
        (lambda: Material("metallic", (1.5, 0.5, 0.5), 0.3, metallic=0.0),
         "albedo must be 3 numbers in [0, 1], got [1.5, 0.5, 0.5]"),
        (lambda: Material("specular", (0.5, 0.5, 0.5), 0.3), "a specular-workflow Material needs specular_f0=..."),
        (lambda: Material("specular", (0.5, 0.5, 0.5), 0.3, specular_f0=(0.04,) * 3, fresnel="f82"),
         "a specular-workflow Material needs f82_tint=..."),
        (lambda: Material("metallic", (0.5, 0.5, 0.5), 0.3, metallic=0.0, fresnel="f82"),
         "fresnel 'f82' takes the specular workflow (model=\"specular\"), got model 'metallic'"),
        (lambda: Material.conductor((0.0, 1.0, 1.0), (3.0, 3.0, 3.0), 0.3),
         "eta must be 3 numbers in (0, 10000], got [0.0, 1.0, 1.0]"),
    ]
    for call, message in cases:
        with pytest.raises(InputError) as info:
            call()
        assert message in str(info.value) and "\n" not in str(info.value), (message, str(info.value))
    # the factories' materials and a hand-built one in range still build
    assert Material("metallic", (0.5, 0.5, 0.5), 0.3, metallic=0.0) == Material.metallic_workflow(0.5, 0.0, 0.3)


def test_a_material_of_gradients_is_not_checked():
    """JAX rebuilds a Material of gradients (or any leaves) without its checks: a negative
    roughness there is a gradient, not a mistake; traced values are never checked either."""
    from pbrfit import Material
    material = Material.metallic_workflow((0.5, 0.5, 0.5), 0.0, 0.3)
    flipped = jax.tree_util.tree_map(lambda x: -np.asarray(x) - 1.0, material)      # NumPy leaves, out of range
    assert isinstance(flipped, Material) and float(flipped.roughness) == pytest.approx(-1.3)
    doubled = jax.jit(lambda m: m.roughness * 2)(Material("metallic", (0.5,) * 3, 0.3, metallic=0.0))
    assert float(doubled) == pytest.approx(0.6)
    assert float(jax.grad(lambda r: Material("metallic", (0.5,) * 3, r, metallic=0.0).roughness ** 2)(-0.5)) == -1.0


def test_the_float64_copies_of_the_terms_hold_to_brdfs():
    """``conventions.k_direct``, ``k_ibl`` (NumPy only, for the command line's start-up) and
    ``Material.alpha`` (float64, a material's report and exports) are brdf's formulas written
    again: equal to brdf's float32 JAX values to float32 rounding (2 ulp, rtol 2.4e-7), the
    floor of alpha below roughness sqrt(ALPHA_MIN) included."""
    from pbrfit import Material
    from pbrfit import conventions as C
    r = np.array([0.0, 0.01, 0.03, 0.0316, 0.04, 0.3, 0.5, 0.77, 1.0])
    r32 = jnp.asarray(r, jnp.float32)
    np.testing.assert_allclose(C.k_direct(r), B.k_direct(r32), rtol=2.4e-7)
    np.testing.assert_allclose(C.k_ibl(r), B.k_ibl(r32), rtol=2.4e-7)
    alpha = [Material.metallic_workflow((0.5, 0.5, 0.5), 0.0, float(x)).alpha for x in r]
    np.testing.assert_allclose(alpha, B.alpha_from_roughness(r32), rtol=2.4e-7)
    assert alpha[:3] == [B.ALPHA_MIN] * 3


def test_ndf_ggx_hand_values():
    # alpha = 1: D = 1 / pi for every n.h
    assert np.allclose(B.ndf_ggx(jnp.array([0.0, 0.3, 1.0]), 1.0), 1 / math.pi)
    # peak: D(n.h = 1) = 1 / (pi alpha^2)
    assert math.isclose(float(B.ndf_ggx(1.0, 0.25)), 1 / (math.pi * 0.0625), rel_tol=1e-6)
    a, c = 0.5, 0.8
    expected = a**2 / (math.pi * (c**2 * (a**2 - 1) + 1) ** 2)
    assert math.isclose(float(B.ndf_ggx(c, a)), expected, rel_tol=1e-6)


def test_ndf_ggx_from_the_sine_keeps_a_sharp_peak_in_float32():
    """GGX's D at roughness 0.05 (alpha^2 = 6.25e-6) across its peak, against float64. From
    ``sin2_h = 1 - (n.h)^2`` (as pbrfit's Incidence carries it, from the cross product) float32
    keeps its precision: 2e-7 measured, 1e-5 leaves room for another CPU's roundings. From a
    float32 ``n.h`` it cannot: near 1 float32 rounds ``n.h`` by 6e-8 (IEEE's on every machine),
    a few percent of ``alpha^2`` -- 2e-2 off, which is why the incidence carries the sine."""
    alpha = 0.05 ** 2
    theta = np.linspace(0.0, 3 * alpha, 61)
    want = alpha ** 2 / (math.pi * (np.sin(theta) ** 2 + np.cos(theta) ** 2 * alpha ** 2) ** 2)
    from_sine = np.asarray(B.ndf_ggx(None, np.float32(alpha), (np.sin(theta) ** 2).astype(np.float32)))
    from_cosine = np.asarray(B.ndf_ggx(np.cos(theta).astype(np.float32), np.float32(alpha)))
    np.testing.assert_allclose(from_sine, want, rtol=1e-5)
    assert np.abs(from_cosine / want - 1).max() > 5e-3
    # either way it is the lecture's formula, in float64, where float32 holds the cosine
    c = np.linspace(0.0, 1.0, 11)
    for a in (0.1, 0.5, 1.0):
        lecture = a ** 2 / (math.pi * (c ** 2 * (a ** 2 - 1) + 1) ** 2)
        np.testing.assert_allclose(B.ndf_ggx(c.astype(np.float32), a), lecture, rtol=1e-5)
        np.testing.assert_allclose(B.ndf_ggx(None, a, (1 - c ** 2).astype(np.float32)), lecture, rtol=1e-5)


def test_roughness_maps_to_alpha_squared():
    assert math.isclose(float(B.alpha_from_roughness(0.5)), 0.25, rel_tol=1e-7)
    assert float(B.alpha_from_roughness(0.0)) == pytest.approx(B.ALPHA_MIN)


def test_schlick_ggx_and_k_hand_values():
    assert float(B.k_direct(0.5)) == pytest.approx(1.5**2 / 8)
    assert float(B.k_direct(0.0)) == pytest.approx(0.125)
    assert float(B.k_ibl(0.5)) == pytest.approx(0.125)
    assert float(B.geometry_schlick_ggx(0.5, 0.5)) == pytest.approx(0.5 / (0.25 + 0.5))
    assert float(B.geometry_schlick_ggx(1.0, 0.3)) == pytest.approx(1.0)
    assert float(B.geometry_schlick_ggx(0.0, 0.3)) == 0.0
    k = 1.3**2 / 8
    g1 = lambda c: c / (c * (1 - k) + k)
    assert float(B.geometry_smith(0.6, 0.9, 0.3)) == pytest.approx(g1(0.6) * g1(0.9), rel=1e-6)


def test_exact_smith_g1_hand_values():
    # 2 / (1 + sqrt(1 + alpha^2 tan^2 theta)) at cos = 0.5 (tan^2 = 3), alpha = 0.5
    assert float(B.geometry_smith_ggx_g1(0.5, 0.5)) == pytest.approx(2 / (1 + math.sqrt(1.75)), rel=1e-6)
    assert float(B.geometry_smith_ggx_g1(1.0, 0.7)) == pytest.approx(1.0)
    assert float(B.geometry_smith_ggx_g1(0.0, 0.7)) == 0.0
    r = 0.6
    alpha = r * r
    g1 = lambda c: 2 / (1 + math.sqrt(1 + alpha**2 * (1 - c * c) / (c * c)))
    assert float(B.geometry_smith(0.4, 0.7, r, "smith-ggx")) == pytest.approx(g1(0.4) * g1(0.7), rel=1e-6)
    # At alpha = 1 (roughness 1) Schlick-GGX with k_direct = 0.5 equals the exact term.
    c = jnp.linspace(0.01, 1, 50)
    assert np.allclose(B.geometry_smith_ggx_g1(c, 1.0), B.geometry_schlick_ggx(c, B.k_direct(1.0)), atol=1e-6)


def test_unknown_geometry_is_named():
    with pytest.raises(ValueError, match="unknown geometry 'beckmann'"):
        B.geometry_smith(0.5, 0.5, 0.5, "beckmann")


def test_cook_torrance_and_lambert_hand_values():
    spec = B.cook_torrance(2.0, jnp.array([0.5, 0.25, 1.0]), 0.8, 0.5, 0.4)
    assert np.allclose(spec, np.array([0.5, 0.25, 1.0]) * 2.0 * 0.8 / (4 * 0.5 * 0.4))
    assert np.allclose(B.lambert(jnp.array([1.0, 0.5, 0.0])), np.array([1.0, 0.5, 0.0]) / math.pi)
    # guarded: both cosines 0 gives a finite 0 (G is 0 there)
    assert np.allclose(B.cook_torrance(1.0, jnp.ones(3), 0.0, 0.0, 0.0), 0.0)


def _brdf_by_hand(nv, nl, nh, hv, f0, diffuse, r):
    a = r * r
    F = [f + (1 - f) * (1 - hv) ** 5 for f in f0]
    D = a * a / (math.pi * (nh * nh * (a * a - 1) + 1) ** 2)
    k = (r + 1) ** 2 / 8
    G = nv / (nv * (1 - k) + k) * nl / (nl * (1 - k) + k)
    return [(1 - Fc) * dc / math.pi + D * Fc * G / (4 * nv * nl) for Fc, dc in zip(F, diffuse)]


def test_full_brdf_against_hand_computation():
    args = (0.8, 0.6, 0.95, 0.9, [0.04, 0.5, 0.9], [0.6, 0.3, 0.1], 0.4)
    got = B.f_r(*args[:4], jnp.array(args[4]), jnp.array(args[5]), args[6])
    assert np.allclose(got, _brdf_by_hand(*args), rtol=1e-5)


def _random_frame(rng, n):
    """Random unit normals with view and light directions above their horizon."""
    def unit(x):
        return x / np.linalg.norm(x, axis=-1, keepdims=True)

    normal = unit(rng.normal(size=(n, 3)))
    def above(x):
        x = unit(x)
        cos = (x * normal).sum(-1, keepdims=True)
        return np.where(cos < 0, x - 2 * cos * normal, x)
    return normal, above(rng.normal(size=(n, 3))), above(rng.normal(size=(n, 3)))


@pytest.mark.parametrize("geometry", ["schlick-ggx", "smith-ggx"])
def test_brdf_is_reciprocal(geometry):
    rng = np.random.default_rng(1)
    n, v, l = _random_frame(rng, 500)
    h = (v + l) / np.linalg.norm(v + l, axis=-1, keepdims=True)
    dot = lambda a, b: np.clip((a * b).sum(-1), 0, 1)
    f0, diffuse = jnp.array([0.9, 0.6, 0.3]), jnp.array([0.2, 0.5, 0.7])
    for r in (0.1, 0.5, 1.0):
        forward = B.f_r(dot(n, v), dot(n, l), dot(n, h), dot(h, v), f0, diffuse, r, geometry)
        backward = B.f_r(dot(n, l), dot(n, v), dot(n, h), dot(h, l), f0, diffuse, r, geometry)
        assert np.allclose(forward, backward, rtol=2e-4, atol=1e-6)


# --- hemisphere integrals -----------------------------------------------------------------

def _half_vector_quadrature(alpha, n_theta=1500, n_phi=192):
    """Nodes h over the hemisphere around n = z with weights dω_h; theta is graded towards
    the pole on the scale of alpha so that narrow lobes are resolved."""
    u = (np.arange(n_theta) + 0.5) / n_theta
    # theta = atan(s tan(u pi/2)) concentrates nodes within ~s of the pole.
    s = max(alpha, 0.02)
    theta = np.arctan(s * np.tan(u * np.pi / 2))
    dtheta = s * (np.pi / 2) / (np.cos(u * np.pi / 2) ** 2 + (s * np.sin(u * np.pi / 2)) ** 2) / n_theta
    phi = (np.arange(n_phi) + 0.5) / n_phi * 2 * np.pi
    th, ph = np.meshgrid(theta, phi, indexing="ij")
    h = np.stack([np.sin(th) * np.cos(ph), np.sin(th) * np.sin(ph), np.cos(th)], -1)
    w = (np.sin(th) * dtheta[:, None]) * (2 * np.pi / n_phi)
    return h.reshape(-1, 3), w.ravel()


@pytest.mark.parametrize("roughness", [0.1, 0.3, 0.6, 1.0])
def test_ggx_ndf_is_normalised(roughness):
    # ∫ D(h) (n.h) dω_h = 1: the projected microfacet area equals the macro surface.
    alpha = roughness**2
    h, w = _half_vector_quadrature(alpha)
    total = float(np.sum(np.asarray(B.ndf_ggx(jnp.asarray(h[:, 2]), alpha), np.float64) * h[:, 2] * w))
    assert total == pytest.approx(1.0, abs=2e-3)


def directional_albedo(view_cos, f0, diffuse, roughness, geometry):
    """∫ f_r(v, l) (n.l) dω_l, integrated over half vectors (dω_l = 4 (v.h) dω_h)."""
    h, w = _half_vector_quadrature(max(roughness**2, B.ALPHA_MIN))
    v = np.array([math.sqrt(1 - view_cos**2), 0.0, view_cos])
    hv = h @ v
    l = 2 * hv[:, None] * h - v
    ok = (hv > 0) & (l[:, 2] > 0)
    nl, nh = np.clip(l[:, 2], 0, 1), h[:, 2]
    f = np.asarray(B.f_r(jnp.full(len(h), view_cos), jnp.asarray(nl), jnp.asarray(nh),
                          jnp.asarray(np.clip(hv, 0, 1)), jnp.asarray(f0), jnp.asarray(diffuse),
                          roughness, geometry), np.float64)
    return np.sum(f * (nl * 4 * hv * w * ok)[:, None], axis=0)


def test_quadrature_integrates_lambert_to_its_albedo():
    # The quadrature itself: a Lambertian of albedo 1, ∫ (1/pi) (n.l) dω_l = 1.
    h, w = _half_vector_quadrature(1.0)
    v = np.array([0.0, 0.0, 1.0])
    hv = h @ v
    l = 2 * hv[:, None] * h - v
    integral = np.sum(np.clip(l[:, 2], 0, None) / math.pi * 4 * hv * w * (l[:, 2] > 0))
    assert integral == pytest.approx(1.0, abs=2e-3)


@pytest.mark.parametrize("geometry", ["schlick-ggx", "smith-ggx"])
@pytest.mark.parametrize("roughness", [0.1, 0.3, 0.6, 1.0])
def test_energy_conservation(geometry, roughness):
    # The specular lobe (white furnace, F0 = 1, no diffuse) never reflects more than it
    # receives, from any view; it loses energy only to single scattering.
    for view_cos in (1.0, 0.7, 0.4, 0.2, 0.1):
        a = directional_albedo(view_cos, [1.0] * 3, [0.0] * 3, roughness, geometry)
        assert np.all(a <= 1.0 + 3e-3), (view_cos, a)
    # The whole BRDF with a white diffuse albedo (the worst case), over a grid of F0, seen
    # head-on and at 45 degrees: directional albedo <= 1.
    for view_cos in (1.0, 0.7):
        for f0 in (0.0, 0.02, 0.04, 0.17, 0.5, 0.9, 1.0):
            a = directional_albedo(view_cos, [f0] * 3, [1.0] * 3, roughness, geometry)
            assert np.all(a <= 1.0 + 3e-3), (view_cos, f0, a)


def test_exact_smith_keeps_a_smooth_white_furnace_at_one():
    a = directional_albedo(0.2, [1.0] * 3, [0.0] * 3, 0.1, "smith-ggx")
    assert a[0] == pytest.approx(1.0, abs=5e-3)


def test_lecture_kd_is_not_energy_conserving_at_grazing_views():
    # kD = 1 - F(h.v) weights the diffuse term by the Fresnel of each light direction, not by
    # what the specular lobe took: seen at grazing angles, a white diffuse base plus a smooth
    # coat returns more than it receives (documented in the README, "The model", as directional
    # albedos 1.10 and 1.30: those figures, each to 0.05, far beyond the quadrature's 3e-3).
    total = directional_albedo(0.2, [0.02] * 3, [1.0] * 3, 0.1, "schlick-ggx")[0]
    assert 1.05 < total < 1.15
    total = directional_albedo(0.2, [0.02] * 3, [1.0] * 3, 0.1, "smith-ggx")[0]
    assert 1.25 < total < 1.35


# --- finite values and gradients ------------------------------------------------------------

@pytest.mark.parametrize("geometry", ["schlick-ggx", "smith-ggx"])
def test_gradients_finite_at_edge_cases(geometry):
    # grazing view (n.v -> 0), light below the horizon, light opposite the view (h undefined)
    cosines = jnp.array([
        [0.0, 0.5, 0.3, 0.9],   # n.v = 0
        [1e-7, 0.5, 0.3, 0.9],  # n.v -> 0
        [0.5, 0.0, 0.2, 0.3],   # light at the horizon / below it (clamped to 0)
        [0.0, 0.0, 0.0, 0.0],   # everything degenerate
        [1.0, 1.0, 1.0, 1.0],   # mirror direction, the NDF's peak
    ])

    def total(params):
        f0, diffuse, roughness = params
        out = B.f_r(cosines[:, 0], cosines[:, 1], cosines[:, 2], cosines[:, 3], f0, diffuse,
                     roughness, geometry)
        return jnp.sum(out * cosines[:, 1:2])

    for roughness in (0.0, 1e-4, B.ALPHA_MIN**0.5, 0.05, 0.5, 1.0):
        for f0 in (0.0, 0.04, 1.0):
            params = (jnp.full(3, f0), jnp.array([0.0, 0.5, 1.0]), jnp.asarray(roughness))
            value, grads = jax.value_and_grad(total)(params)
            assert np.isfinite(float(value))
            assert all(np.all(np.isfinite(g)) for g in grads), (roughness, f0, grads)


@settings(max_examples=60, deadline=None)
@given(st.floats(0, 1), st.floats(0, 1), st.floats(0, 1), st.floats(0, 1),
       st.floats(0, 1), st.floats(0, 1), st.floats(0, 1), st.sampled_from(B.GEOMETRIES))
def test_brdf_finite_and_non_negative(nv, nl, nh, hv, f0, diffuse, roughness, geometry):
    out = np.asarray(B.f_r(nv, nl, nh, hv, jnp.full(3, f0), jnp.full(3, diffuse), roughness, geometry))
    assert np.all(np.isfinite(out)) and np.all(out >= 0)
