"""Fresnel beyond Schlick: Hoffman's F82 tint and the exact conductor, in the BRDF, the
renderer and the fit (issue: Fresnel beyond Schlick).

The fits here are of pbrfit's own noise-free renders in a scene whose lights reach grazing
half-vector angles (h.v down to cos 75 degrees): where the curves differ from Schlick's. The
tolerances are those of float32 fits of noise-free images (1e-3 and below), with a margin for
another CPU's rounding.
"""

import json

import jax.numpy as jnp
import numpy as np
import pytest

from pbrfit import InputError, Material, fit, render, write_image
from pbrfit.brdf import (
    F82_COS,
    GEOMETRIES,
    conductor_from_edge_tint,
    edge_tint_from_conductor,
    f0_from_conductor,
    fresnel,
    fresnel_conductor,
    fresnel_f82,
    fresnel_schlick,
    schlick_82,
)
from pbrfit.cli import main
from pbrfit.ior import fresnel_reflectance
from pbrfit.reference import F82_LIGHTS, grazing_scene, mitsuba_render

#: Measured-like indices: aluminium and gold at about 650, 550, 450 nm.
ALUMINIUM = ((1.66, 0.88, 0.52), (9.22, 6.27, 4.84))
GOLD = ((0.14, 0.38, 1.44), (3.98, 2.39, 1.60))




def test_the_conductor_curve_is_the_exact_fresnel_equations():
    c = np.linspace(0.0, 1.0, 21)
    for eta, k in (ALUMINIUM, GOLD):
        ours = np.asarray(fresnel_conductor(c, np.array(eta), np.array(k)))
        exact = np.stack([fresnel_reflectance(e + 1j * kk, c) for e, kk in zip(eta, k)], -1)   # complex NumPy
        np.testing.assert_allclose(ours, exact, atol=2e-6)      # float32 against float64
        np.testing.assert_allclose(ours[-1], np.asarray(f0_from_conductor(np.array(eta), np.array(k))), atol=1e-6)


def test_the_f82_curve_is_hoffmans():
    f0, tint = np.array([0.91, 0.6, 0.2]), np.array([0.75, 0.9, 1.2])
    c = np.linspace(0.0, 1.0, 21)
    np.testing.assert_allclose(np.asarray(fresnel_f82(c, f0, np.ones(3))), np.asarray(fresnel_schlick(c, f0)),
                               atol=1e-7)                       # a tint of 1 is Schlick
    np.testing.assert_allclose(np.asarray(fresnel_f82(1 / 7, f0, tint)), tint * np.asarray(fresnel_schlick(1 / 7, f0)),
                               rtol=1e-6)                       # the tint is F(82 deg) over Schlick's
    ends = np.asarray(fresnel_f82(np.array([1.0, 0.0]), f0, tint))
    np.testing.assert_allclose(ends, [f0, np.ones(3)], atol=1e-7)   # exact head-on and at grazing


def test_schlick_at_82_degrees_is_one_formula_for_numpy_and_jax():
    """The F82 curve, the renderer's F82 bases and the MaterialX export's tint take Schlick's
    reflectance at 1/7 from :func:`schlick_82`: on NumPy arrays it stays NumPy (an export is
    host work) and equals Schlick's curve there, to float32 rounding of the curve's weight."""
    f0 = np.array([0.91, 0.6, 0.2])
    host = schlick_82(f0)
    assert type(host) is np.ndarray and host.dtype == np.float64
    np.testing.assert_allclose(host, np.asarray(fresnel_schlick(F82_COS, f0)), rtol=1e-6)
    np.testing.assert_allclose(np.asarray(schlick_82(jnp.asarray(f0, jnp.float32))), host, rtol=1e-6)


def test_the_edge_tint_is_a_change_of_variables_of_every_conductor():
    for eta, k in (ALUMINIUM, GOLD, ((1.5, 1.5, 1.5), (0.0, 0.0, 0.0))):
        r, g = (np.asarray(x) for x in edge_tint_from_conductor(np.array(eta), np.array(k)))
        back = [np.asarray(x) for x in conductor_from_edge_tint(r, g)]
        assert np.all((0 <= g) & (g <= 1))
        np.testing.assert_allclose(back[0], eta, rtol=1e-4)
        np.testing.assert_allclose(back[1], k, rtol=1e-4, atol=1e-3)


@pytest.mark.parametrize("f0", [0.04, 0.3, 0.7])
def test_the_reflectance_is_smooth_in_the_edge_tint_where_k_reaches_0(f0):
    """At edge tint 0 (the largest eta an F0 allows) the conductor is a dielectric, k = 0 (to
    1e-5: 1e-6 under the root's floor; a cancellation made it 1e-3 at F0 0.3; and past 0, where
    an unbounded solver's trial step may go, still k = 0, not NaN), and ``k =
    sqrt(k^2)`` has an infinite derivative there while the reflectance, a function of ``k^2``,
    has none: its derivative in the tint is finite and the one-sided difference's (``k^2`` is
    linear in the tint there, so a step of 1e-3 is good to about 1e-3 of it; float32)."""
    import jax
    import jax.numpy as jnp

    def reflectance(g, c=jnp.float32(0.3)):
        return fresnel_conductor(c, *conductor_from_edge_tint(jnp.float32(f0), g))[0]

    assert float(conductor_from_edge_tint(jnp.float32(f0), jnp.float32(0.0))[1]) < 1e-5
    assert float(conductor_from_edge_tint(jnp.float32(f0), jnp.float32(-1e-3))[1]) < 1e-5   # past the box: no NaN
    at_0 = float(jax.grad(reflectance)(jnp.float32(0.0)))
    step = float(reflectance(jnp.float32(1e-3)) - reflectance(jnp.float32(0.0))) / 1e-3
    assert np.isfinite(at_0) and at_0 == pytest.approx(step, rel=1e-2)


def test_a_conductor_with_a_channel_at_edge_tint_0_keeps_its_standard_errors():
    """A metal whose blue channel is a dielectric (k = 0, edge tint 0: on its bound) fitted with
    the conductor curve: F0 and roughness recovered (1e-3, as the fits above) and every standard
    error given. The derivative of k at 0 made the Jacobian NaN in that channel, and every
    parameter "not constrained by the images"."""
    scene = grazing_scene(48)
    truth = Material.conductor((0.2, 0.5, 1.5), (3.0, 2.4, 0.0), 0.35)
    r = fit(render(truth, scene, geometry="smith-ggx"), scene, model="specular", geometry="smith-ggx",
            fresnel="conductor")
    assert r.converged and not r.warnings, r.warnings
    np.testing.assert_allclose(r.f0, truth.f0, atol=1e-3)
    assert r.material.roughness == pytest.approx(0.35, abs=1e-3)
    assert all(e is not None for key in ("f0", "edge_tint", "roughness") for e in np.atleast_1d(r.stderr[key]))


@pytest.mark.parametrize("geometry", GEOMETRIES)
@pytest.mark.parametrize("material", [
    Material.specular_workflow((0.91, 0.92, 0.92), (0.02, 0.02, 0.02), 0.3, f82_tint=(0.75, 0.8, 0.85)),
    Material.conductor(*GOLD, 0.4, diffuse=(0.05, 0.1, 0.2)),
    Material.metallic_workflow((0.8, 0.35, 0.2), 0.3, 0.27),
    Material.specular_workflow((0.05, 0.04, 0.03), (0.6, 0.2, 0.1), 0.05),
], ids=["f82", "conductor", "schlick-metallic", "schlick-specular-sharp"])
def test_the_shading_terms_render_the_light_loop(material, geometry):
    """render() goes through the shading terms (the fit's form: Schlick's sum ``diffuse (1 - F0)
    / pi A + F0 B + C``, F82's two more bases, the conductor's curve per light); the light loop is
    the lecture's. Both are float32 sums of the same products grouped differently: they differ by
    up to 2.6e-7 of the image's peak here (about 2 float32 ulp); 2e-6 of the peak leaves 8x for
    another CPU's rounding, and a term left out or doubled is 1e-3 of it or more."""
    import jax.numpy as jnp

    from pbrfit.geometry import incidence, light_arrays, pixel_geometry
    from pbrfit.shading import outgoing_radiance
    scene = grazing_scene(48)
    image = render(material, scene, geometry=geometry)
    geom = pixel_geometry(scene)
    idx = np.flatnonzero(geom.mask)
    inc = incidence(geom.normal.reshape(-1, 3)[idx], geom.position.reshape(-1, 3)[idx], light_arrays(scene))
    loop = np.asarray(outgoing_radiance(inc, jnp.asarray(material.f0, jnp.float32),
                                        jnp.asarray(material.diffuse, jnp.float32), material.roughness,
                                        geometry, material.fresnel, material.fresnel_params()))
    np.testing.assert_allclose(image.reshape(-1, 3)[idx], loop, rtol=0, atol=2e-6 * loop.max())
    if material.fresnel != "schlick":     # and it is not Schlick's image: the grazing lights see the difference
        schlick = render(Material.specular_workflow(material.f0, material.diffuse, material.roughness), scene,
                         geometry=geometry)
        assert np.abs(schlick - image).max() > 0.01 * image.max()


@pytest.fixture(scope="module")
def fits():
    """Noise-free renders of an F82 metal and of aluminium, each fitted with Schlick and with its own curve."""
    scene = grazing_scene(48)
    f82 = Material.specular_workflow((0.91, 0.92, 0.92), (0.0, 0.0, 0.0), 0.3, f82_tint=(0.75, 0.8, 0.85))
    al = Material.conductor(*ALUMINIUM, 0.4)
    out = {}
    for name, truth in (("f82", f82), ("conductor", al)):
        image = render(truth, scene, geometry="smith-ggx")
        out[name] = {fr: fit(image, scene, model="specular", geometry="smith-ggx", fresnel=fr)
                     for fr in ("schlick", name)}
        out[name]["truth"] = truth
    return out


def test_f82_fits_recover_f0_the_tint_and_roughness(fits):
    r, truth = fits["f82"]["f82"], fits["f82"]["truth"]
    assert r.converged and r.material.fresnel == "f82"
    np.testing.assert_allclose(r.f0, truth.f0, atol=2e-3)
    np.testing.assert_allclose(r.material.f82_tint, truth.f82_tint, atol=0.02)
    # the grazing scene's half vectors at 60 and 75 degrees: exact for Hoffman's own curve, but
    # where it departs from a measured metal's, and the result says so
    assert any("of the lit samples see their light with half vectors 47-80 degrees" in w and "--fresnel conductor" in w
               for w in r.warnings), r.warnings
    assert r.material.roughness == pytest.approx(0.3, abs=2e-3)
    assert all(e is not None and e >= 0 for e in r.stderr["f82_tint"])


def test_conductor_fits_recover_f0_and_roughness_and_beat_schlick(fits):
    r, schlick, truth = fits["conductor"]["conductor"], fits["conductor"]["schlick"], fits["conductor"]["truth"]
    assert r.converged and r.material.fresnel == "conductor"
    np.testing.assert_allclose(r.f0, truth.f0, atol=2e-3)
    assert r.material.roughness == pytest.approx(0.4, abs=2e-3)
    # the exact curve's image: Schlick's fit explains it measurably worse
    assert schlick.rms > 5 * r.rms
    assert max(schlick.stderr["f0"]) > 0 and all(e is not None for e in r.stderr["edge_tint"])


def test_fresnel_from_the_command_line(tmp_path, capsys):
    scene = grazing_scene(48)
    (tmp_path / "s.json").write_text(json.dumps(scene.to_dict()))
    write_image(tmp_path / "al.exr", render(Material.conductor(*ALUMINIUM, 0.4), scene))
    argv = ["fit", str(tmp_path / "al.exr"), "--scene", str(tmp_path / "s.json")]
    assert main([*argv, "--fresnel", "conductor", "--json", str(tmp_path / "r.json")]) == 0
    out = capsys.readouterr().out
    assert "fresnel conductor" in out and "edge tint" in out and "(the complex index per channel)" in out
    data = json.loads((tmp_path / "r.json").read_text())
    assert data["fresnel"] == "conductor" and data["model"] == "specular"
    np.testing.assert_allclose(data["eta"], ALUMINIUM[0], rtol=2e-3)      # (3e-5 on one machine)
    np.testing.assert_allclose(data["f0"], np.asarray(f0_from_conductor(*map(np.array, ALUMINIUM))), atol=2e-3)
    # the result reads back as the same material
    assert Material.from_dict(data).fresnel == "conductor"
    assert main([*argv, "--fresnel", "f82", "--model", "metallic"]) == 2
    assert "--fresnel f82 fits the specular workflow" in capsys.readouterr().err
    assert main([*argv, "--fresnel", "fresnel"]) == 2
    assert "unknown fresnel 'fresnel'; choose one of schlick, f82, conductor" in capsys.readouterr().err


def _mitsuba_metal(metal, alpha):
    """Mitsuba's roughconductor of its measured ``metal`` (GGX ``alpha``), its eta, k and F0."""
    import mitsuba as mi
    mi.set_variant("scalar_rgb")
    bsdf = {"type": "roughconductor", "material": metal, "alpha": alpha, "distribution": "ggx"}
    params = mi.traverse(mi.load_dict(bsdf))
    eta, k = np.array(params["eta.value"]), np.array(params["k.value"])
    return bsdf, eta, k, np.asarray(f0_from_conductor(eta, k))


def _inner(scene, n_dot_v: float = 0.3):
    """The sphere's pixels with n.v above ``n_dot_v``: the silhouette's, where a 48-pixel
    sphere's few pixels see Mitsuba's and pbrfit's rays at angles too grazing to compare, left
    out."""
    from pbrfit.geometry import pixel_geometry
    geom = pixel_geometry(scene)
    return geom.mask & (geom.normal[..., 2] > n_dot_v)


@pytest.mark.parametrize("metal", ["Au", "Al", "Cr", "Cu", "Ni_palik"])
def test_mitsuba_conductors_are_recovered_by_the_conductor_curve(metal):
    """Mitsuba 3's roughconductor with its measured metals (RGB variant) at alpha 0.05, 0.2 and
    0.5, each pixel its square's average (box filter, 16x16 stratified rays), fitted with
    ``supersample=4``: F0 within 0.01 and alpha within 3 % (measured at 48x48: 0.0037 and
    1.1 % at worst, at alpha 0.05), Schlick's fit further off in F0. At alpha 0.05 the
    highlight is a few pixels wide: pixel centres alone (``supersample=1``) miss the bounds
    (gold: F0 0.034 off, alpha 2.3 %)."""
    scene = grazing_scene(48)
    inner = _inner(scene)
    for alpha in (0.05, 0.2, 0.5):
        bsdf, eta, k, f0 = _mitsuba_metal(metal, alpha)
        image = mitsuba_render(bsdf, scene, footprint="area")
        exact = fit(image, scene, model="specular", geometry="smith-ggx", fresnel="conductor", mask=inner,
                    supersample=4)
        schlick = fit(image, scene, model="specular", geometry="smith-ggx", mask=inner, supersample=4)
        assert exact.converged
        assert np.abs(np.subtract(exact.f0, f0)).max() < 0.01, (alpha, exact.f0, f0)
        assert exact.alpha == pytest.approx(alpha, rel=0.03)
        assert np.abs(np.subtract(schlick.f0, f0)).max() > np.abs(np.subtract(exact.f0, f0)).max()


def _f82_of(material):
    """A material's reflectance at 82 degrees by its own Fresnel curve (``f82``: tint x Schlick)."""
    return np.asarray(fresnel(F82_COS, np.asarray(material.f0), material.fresnel, material.fresnel_params()))


@pytest.mark.parametrize("metal", ["Au", "Al", "Cr", "Cu", "Ni_palik"])
def test_mitsuba_metals_are_recovered_by_the_f82_curve(metal):
    """The F82 curve on Mitsuba's measured metals at alpha 0.05, 0.2 and 0.5 under
    :data:`~pbrfit.reference.F82_LIGHTS` (half vectors at 10, 22.5, 35 and 82 degrees: where
    Hoffman's curve meets the metal's, none where it departs): F0 within 0.01, alpha within
    3 % and the fitted reflectance at 82 degrees within 0.03 of the exact one of Mitsuba's
    eta, k (measured: 0.0035, 0.5 % and 0.017 at worst), with no warning: rough gold's F0 and
    diffuse in red trade off (correlation -0.993), but its diffuse is held on its bound 0, which
    pins it (its F0 in red 0.9666 for 0.9667: a held parameter trades with none; with every
    parameter taken as free, the diffuse's standard error is 0.022, and that was a warning).
    Schlick's curve,
    which cannot bend to the 82-degree light, explains the sharp highlights (alpha 0.05) worse:
    RMS residual 2.1x (gold) to 34x (chromium) the F82 curve's. The fourth light, behind
    the sphere, lights only a crescent at n.v 0.1-0.28: 64 pixels across and that crescent
    kept (at 48 pixels it is under a pixel wide and F82 misses by 0.05)."""
    scene = grazing_scene(64, F82_LIGHTS)
    inner = _inner(scene, 0.1)
    for alpha in (0.05, 0.2, 0.5):
        bsdf, eta, k, f0 = _mitsuba_metal(metal, alpha)
        image = mitsuba_render(bsdf, scene, footprint="area")
        f82 = fit(image, scene, model="specular", geometry="smith-ggx", fresnel="f82", mask=inner, supersample=4)
        assert f82.converged, (alpha, f82.message)
        assert not f82.warnings, (alpha, f82.warnings)
        assert np.abs(np.subtract(f82.f0, f0)).max() < 0.01, (alpha, f82.f0, f0)
        assert f82.alpha == pytest.approx(alpha, rel=0.03)
        exact = np.asarray(fresnel_conductor(np.asarray(F82_COS), eta, k))
        assert np.abs(_f82_of(f82.material) - exact).max() < 0.03, (alpha, _f82_of(f82.material), exact)
        if alpha == 0.05:
            schlick = fit(image, scene, model="specular", geometry="smith-ggx", mask=inner, supersample=4)
            assert schlick.rms > 1.5 * f82.rms, (schlick.rms, f82.rms)


def test_f82_fits_of_the_tables_metals_agree_with_its_f82(tmp_path, capsys):
    """``pbrfit table``'s Au, Al, Cr, Cu and Ni (Rec.2020 linear, where gold's F0 is in gamut;
    in sRGB its red is 1.04), each made the Mitsuba conductor of the table's F0 and F82
    (:func:`~pbrfit.brdf.conductor_from_f0_f82`), rendered at alpha 0.5 under
    :data:`~pbrfit.reference.F82_LIGHTS` and fitted by ``pbrfit fit --fresnel f82``: ``pbrfit
    table --from-fits --material M --colourspace Rec.2020`` puts the fitted F82 within 0.03 of
    the table's (measured: 0.016 at worst), and F0 comes back within 0.01 (0.002)."""
    from pbrfit.brdf import conductor_from_f0_f82
    from pbrfit.table import f0_table
    scene = grazing_scene(64, F82_LIGHTS)
    (tmp_path / "s.json").write_text(json.dumps(scene.to_dict()))
    write_image(tmp_path / "mask.png", np.repeat(_inner(scene, 0.1)[..., None], 3, -1).astype(np.float32),
                encoding="linear")
    for metal in ("Au", "Al", "Cr", "Cu", "Ni"):
        row = f0_table([metal], colourspace="Rec.2020")[0]
        eta, k = (np.asarray(x) for x in conductor_from_f0_f82(np.asarray(row.f0_linear), np.asarray(row.f82_linear)))
        bsdf = {"type": "roughconductor", "alpha": 0.5, "distribution": "ggx",
                "eta": {"type": "rgb", "value": eta.tolist()}, "k": {"type": "rgb", "value": k.tolist()}}
        write_image(tmp_path / f"{metal}.exr", mitsuba_render(bsdf, scene, footprint="area"))
        assert main(["fit", str(tmp_path / f"{metal}.exr"), "--scene", str(tmp_path / "s.json"), "--model", "specular",
                     "--geometry", "smith-ggx", "--fresnel", "f82", "--supersample", "4",
                     "--mask", str(tmp_path / "mask.png"), "--json", str(tmp_path / f"{metal}.json")]) == 0
        capsys.readouterr()
        assert main(["table", "--from-fits", str(tmp_path / f"{metal}.json"), "--material", metal,
                     "--colourspace", "Rec.2020", "--format", "json"]) == 0
        (fitted,) = json.loads(capsys.readouterr().out)
        np.testing.assert_allclose(fitted["measured_f82"], row.f82_linear)
        assert fitted["f82_difference"] < 0.03, (metal, fitted)
        assert np.abs(np.subtract(fitted["f0"], row.f0_linear)).max() < 0.01, (metal, fitted["f0"], row.f0_linear)


def test_supersampling_fits_highlights_a_few_pixels_wide():
    """A gold sphere at alpha 0.05 whose pixels are area averages (rendered 4x larger and
    binned 4x4, 32x32): fitted at pixel centres, F0 is off by 0.14 and alpha by 55 %; with
    ``supersample=4`` (the same rays) it comes back to float32 rounding, and ``render``'s own
    ``supersample`` is the binned image."""
    truth = Material.conductor(*GOLD, 0.05 ** 0.5)
    scene = grazing_scene(32)
    binned = render(truth, grazing_scene(128), geometry="smith-ggx").reshape(32, 4, 32, 4, 3).mean((1, 3))
    supersampled = render(truth, scene, geometry="smith-ggx", supersample=4)
    np.testing.assert_allclose(supersampled, binned, rtol=1e-4, atol=1e-5 * binned.max())
    centres = fit(binned, scene, model="specular", geometry="smith-ggx", fresnel="conductor")
    area = fit(binned, scene, model="specular", geometry="smith-ggx", fresnel="conductor", supersample=4)
    assert np.abs(np.subtract(centres.f0, truth.f0)).max() > 0.05 and abs(centres.alpha / 0.05 - 1) > 0.2
    np.testing.assert_allclose(area.f0, truth.f0, atol=2e-3)
    assert area.alpha == pytest.approx(0.05, rel=0.01)
    assert area.rms < 0.01 * centres.rms


def test_a_conductor_fit_exported_to_mitsuba_renders_the_input(tmp_path):
    """Mitsuba's gold at alpha 0.2, fitted with the conductor curve, exported as a Mitsuba XML
    roughconductor (eta, k) and rendered by Mitsuba again: within 2 % of the input image
    (summed absolute difference over the summed image; 0.2 % measured at 64x64)."""
    import mitsuba as mi

    from pbrfit.exports import export
    from pbrfit.geometry import pixel_geometry
    mi.set_variant("scalar_rgb")
    scene = grazing_scene(48)
    geom = pixel_geometry(scene)
    image = mitsuba_render({"type": "roughconductor", "material": "Au", "alpha": 0.2, "distribution": "ggx"}, scene)
    result = fit(image, scene, model="specular", geometry="smith-ggx", fresnel="conductor",
                 mask=geom.mask & (geom.normal[..., 2] > 0.3))
    warnings = export(result.material, str(tmp_path / "au.xml"))
    assert not any("eta" in w for w in warnings)
    text = (tmp_path / "au.xml").read_text()
    assert 'type="roughconductor"' in text and '<rgb name="eta"' in text and '<rgb name="k"' in text
    again = mitsuba_render(mi.load_file(str(tmp_path / "au.xml")), scene)
    assert np.abs(again - image).sum() / image.sum() < 0.02


def test_convert_between_f0_f82_and_the_complex_index(capsys):
    """``pbrfit convert``: eta + ik -> F0, F82 and back to the same index (1e-3 relative: the
    bisection's 60 halvings are exact, float32 limits); a pair no conductor reaches is named."""
    import re
    eta, k = GOLD
    assert main(["convert", "--eta", ",".join(map(str, eta)), "--k", ",".join(map(str, k))]) == 0
    out = capsys.readouterr().out
    f0, f82 = (re.search(rf"{name} \(([^)]*)\)", out).group(1) for name in ("-> F0", "F82"))
    assert main(["convert", "--metal-f0", f0.replace(" ", ""), "--f82", f82.replace(" ", "")]) == 0
    back = re.search(r"-> eta \(([^)]*)\), k \(([^)]*)\)", capsys.readouterr().out)
    np.testing.assert_allclose([float(x) for x in back.group(1).split(",")], eta, rtol=1e-3)
    np.testing.assert_allclose([float(x) for x in back.group(2).split(",")], k, rtol=1e-3)
    assert main(["convert", "--metal-f0", "0.9", "--f82", "0.2"]) == 0
    out, err = capsys.readouterr()
    assert "no conductor of that F0 reaches F82 (0.2, 0.2, 0.2)" in err
    assert "-> the nearest conductor: eta (" in out          # not claimed to reach it
    assert main(["convert", "--eta", "1"]) == 2
    assert "--eta and --k go together; pass both" in capsys.readouterr().err


def test_table_compares_fitted_f82_with_the_measured_one(tmp_path, capsys):
    """Aluminium as pbrfit's table measures it (F0 and F82 from refractive-index spectra), made
    a conductor by ``conductor_from_f0_f82``, rendered and fitted with ``--fresnel conductor``:
    ``pbrfit table --from-fits --material Al`` puts the fitted F82 beside the measured one,
    within 0.03 (measured here: under 1e-3; noise-free)."""
    from pbrfit.brdf import conductor_from_f0_f82
    from pbrfit.table import f0_table
    row = f0_table(["Al"])[0]
    eta, k = (np.asarray(x) for x in conductor_from_f0_f82(np.asarray(row.f0_linear), np.asarray(row.f82_linear)))
    scene = grazing_scene(48)
    (tmp_path / "s.json").write_text(json.dumps(scene.to_dict()))
    write_image(tmp_path / "al.exr", render(Material.conductor(eta, k, 0.4), scene))
    assert main(["fit", str(tmp_path / "al.exr"), "--scene", str(tmp_path / "s.json"), "--fresnel", "conductor",
                 "--json", str(tmp_path / "r.json")]) == 0
    capsys.readouterr()
    assert main(["table", "--from-fits", str(tmp_path / "r.json"), "--material", "Al", "--format", "json"]) == 0
    (fitted,) = json.loads(capsys.readouterr().out)
    np.testing.assert_allclose(fitted["measured_f82"], row.f82_linear)
    assert fitted["f82_difference"] < 0.03
    assert main(["table", "--from-fits", str(tmp_path / "r.json"), "--material", "Al"]) == 0
    assert "| F82 (fit) | F82 (measured) | max F82 difference |" in capsys.readouterr().out


def test_bad_supersampling_is_refused_by_name(tmp_path, capsys):
    scene = grazing_scene(16)
    image = np.zeros((16, 16, 3), np.float32)
    for bad in (0, 17, 2.5, True):
        with pytest.raises(InputError, match="supersample must be a whole number from 1 to 16"):
            fit(image, scene, supersample=bad)
        with pytest.raises(InputError, match="supersample must be a whole number from 1 to 16"):
            render(Material.metallic_workflow((0.5, 0.5, 0.5), 0.0, 0.5), scene, supersample=bad)
    write_image(tmp_path / "x.exr", image)
    assert main(["fit", str(tmp_path / "x.exr"), "--supersample", "0"]) == 2
    assert "supersample must be a whole number from 1 to 16 (rays per pixel side), got 0" in capsys.readouterr().err
    (tmp_path / "d.json").write_text("{}")
    assert main(["fit", str(tmp_path / "d.json"), "--supersample", "2"]) == 2
    assert "--supersample applies to single images of a scene" in capsys.readouterr().err


@pytest.mark.parametrize("material", [
    Material.specular_workflow((0.91, 0.92, 0.92), (0.0, 0.0, 0.0), 0.3, f82_tint=(0.75, 0.8, 0.85)),
    Material.conductor(*GOLD, 0.4),
], ids=["f82", "conductor"])
def test_materialx_carries_the_f82_tint_as_openpbr(tmp_path, material):
    """F82 and conductor fits export as OpenPBR metals, which the MaterialX libraries validate:
    ``base_color`` = F0 and ``specular_color`` = the F82 tint, with which OpenPBR's metal
    Fresnel (Hoffman's curve) meets the material's own reflectance at 82 degrees."""
    import MaterialX as mx

    from pbrfit.exports import export, validate_materialx
    warnings = export(material, str(tmp_path / "m.mtlx"))
    text = (tmp_path / "m.mtlx").read_text()
    assert validate_materialx(text)[0]
    doc = mx.createDocument()
    mx.readFromXmlString(doc, text)
    shader = next(n for n in doc.getChildren() if n.getCategory() == "open_pbr_surface")
    base, tint = (np.array(list(shader.getInputValue(n))) for n in ("base_color", "specular_color"))
    assert shader.getInputValue("base_metalness") == 1.0
    assert shader.getInputValue("specular_roughness") == pytest.approx(material.roughness, abs=1e-6)
    np.testing.assert_allclose(base, material.f0, atol=1e-6)
    np.testing.assert_allclose(np.asarray(fresnel_f82(F82_COS, base, tint)), _f82_of(material), atol=1e-5)
    assert any("eta and k" in w for w in warnings) == (material.fresnel == "conductor")
