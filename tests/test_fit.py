"""Fits: round trips on the synthetic set, options, results and bad input."""

import json
import os
import subprocess
import sys

import numpy as np
import pytest
from conftest import SYNTHETIC

from pbrfit import InputError, Material, Scene, fit, read_image, render
from pbrfit.synthetic import add_noise, truth_files

TRUTHS = [json.loads(open(p).read()) for p in truth_files(SYNTHETIC)]
IDS = [t["exr"][:-4] for t in TRUTHS]


@pytest.mark.slow
@pytest.mark.parametrize("truth", TRUTHS, ids=IDS)
def test_exr_round_trip_within_2e_3(truth, synthetic_fits):
    material = Material.from_dict(truth["truth"])
    result = json.loads(synthetic_fits[truth["exr"]].read_text())
    assert result["model"] == material.model and result["converged"]
    f0_err = np.abs(np.subtract(result["f0"], material.f0)).max()
    albedo_err = np.abs(np.subtract(result["albedo"], material.albedo)).max()
    rough_err = abs(result["roughness"] - material.roughness)
    assert f0_err < 2e-3 and albedo_err < 2e-3 and rough_err < 2e-3, (f0_err, albedo_err, rough_err)


@pytest.mark.slow
@pytest.mark.parametrize("truth", TRUTHS, ids=IDS)
def test_noisy_png_round_trip(truth, synthetic_fits):
    material = Material.from_dict(truth["truth"])
    result = json.loads(synthetic_fits[truth["png"]].read_text())
    assert result["clipped_pixels"] == 0  # the set is exposed so that nothing clips
    f0_err = np.abs(np.subtract(result["f0"], material.f0)).max()
    rough_err = abs(result["roughness"] - material.roughness)
    assert f0_err < 0.02 and rough_err < 0.03, (f0_err, rough_err)


@pytest.mark.slow
def test_every_clean_synthetic_fit_is_converged_identifiable_and_no_poor_fit(synthetic_fits):
    """Correlated parameters that the images pin down are no trade-off: none of the 80 fits of
    data_synthetic/ warns, and none is a poor fit (so --strict passes them all)."""
    for name, path in synthetic_fits.items():
        result = json.loads(path.read_text())
        assert result["status"] == "converged" and result["identifiable"], (name, result["warnings"])
        assert result["warnings"] == [] and "poor_fit" not in result, name


@pytest.mark.parametrize("factor", [0.5, 2.0])
def test_a_metal_under_an_unknown_exposure_reaches_its_optimum(small_scene, factor):
    """A metal's F0 and the exposure trade almost exactly (only Schlick's grazing term tells
    them apart): the solver crept along that valley and its tolerances stopped it, "converged"
    with copper's F0 at 0.47 for 0.95 under half the light, 198 standard errors off. The fit is
    asked whether it reached its optimum and solved again from its Gauss-Newton step: noise-free,
    F0 to 0.01 and the exposure to 2 % (float32 fits of a valley this flat). (Its standard errors,
    noise-free, are float32 rounding's: 3-13 of them off on one machine, 80 and 198 before.)"""
    truth = Material.from_table("copper", 0.4)
    r = fit(render(truth, small_scene) * factor, small_scene, scale="exposure")
    assert r.converged, r.message
    assert np.abs(np.subtract(r.f0, truth.f0)).max() < 0.01, r.f0
    assert r.exposure == pytest.approx(factor, rel=0.02)


def test_a_batch_solves_again_only_the_fits_short_of_their_optimum(small_scene):
    """In fit_batch the fits short of their optimum (metals under an unknown exposure) are solved
    again in the batch's own lanes, beside fits that were not: each comes back as its single fit
    does (to 0.01, the valley's own accuracy, as above: the lanes are another program than a
    single fit's, rounded differently, and where the valley is this flat rounding moves where
    along it a solver stops: 7.5e-4 and 4.2e-3 for the copper here, with the Jacobian's sums
    from its tangents and from the render's structure, 0.48 when it was not solved again) and F0
    to 0.01 of the truth."""
    from pbrfit import fit_batch
    materials = [Material.from_table("copper", 0.4), Material.metallic_workflow((0.8, 0.2, 0.1), 0.0, 0.4),
                 Material.from_table("gold", 0.3)]
    images = [render(m, small_scene) * f for m, f in zip(materials, (0.5, 1.0, 2.0))]
    batch = fit_batch(images, small_scene, scale="exposure")
    for m, image, b in zip(materials, images, batch):
        one = fit(image, small_scene, scale="exposure")
        assert b.converged and one.converged
        np.testing.assert_allclose(b.f0, one.f0, atol=0.01)
        assert b.exposure == pytest.approx(one.exposure, rel=0.01)
        assert np.abs(np.subtract(b.f0, m.f0)).max() < 0.01, (b.f0, m.f0)

def test_a_colour_held_on_its_bound_along_the_valley_is_solved_again(small_scene):
    """Copper at roughness 0.3 under twice the light, the exposure fitted: along the valley where
    F0 and the exposure trade, the active set held its red F0 on its bound 1 (0.95 is true), where
    its gradient was below ten times the free ones' (rounding, so flat is the valley), and the
    fit stopped 0.05 off, 7 standard errors, converged and saying nothing. A held parameter whose
    Gauss-Newton step points into the box counts in the distance to the optimum now, and the fit
    is solved again from that step: F0 to 0.01, the valley's accuracy, or a warning says how far
    the optimum lies (measured: 0.001)."""
    truth = Material.from_table("copper", 0.3)
    r = fit(render(truth, small_scene) * 2.0, small_scene, scale="exposure")
    assert r.converged and (np.abs(np.subtract(r.f0, truth.f0)).max() < 0.01 or not r.identifiable), (r.f0, r.warnings)


def test_a_noisy_fit_stops_at_its_optimum_without_shrinking_its_region_on_rounding(small_scene):
    """Gold under 1 % noise, ten seeds. At the optimum a trial step's loss differs from the
    point's by the float32 render's rounding alone, which grows with the residuals (up to ~7 eps
    |r| max|render| was measured); counted as rounding (lm.LOSS_ROUNDING), every fit stops within
    12 steps. With only the floor of a noise-free image, three took 14-22 steps: trials rejected
    on rounding shrank the trust region until its step was 0, at the same point."""
    clean = render(Material.from_table("gold", 0.35), small_scene)
    steps = [fit(add_noise(clean, 0.01, seed), small_scene).iterations for seed in range(10)]
    assert max(steps) <= 12, steps


def test_a_noisy_sharp_fit_stops_where_its_steps_alternate_within_rounding():
    """Gold at roughness 0.1 under 1 % noise, 128x128 (seeds 0 and 2): the Gauss-Newton steps
    alternate between two points whose losses differ by less than their rounding, each step
    accepted as within it and the region never shrinking; two such steps in a row stop the fit
    (36 and 26 steps; the step limit, 288 and 278, without; 58 and 38 with a region that shrank
    on them), where a float64 fit stops to 0.02 of the roughness's standard error (measured); the
    test holds it to the truth within 4 standard errors of the noise."""
    from pbrfit import default_scene

    scene = default_scene(128)
    clean = render(Material.from_table("gold", 0.1), scene)
    for seed in (0, 2):
        r = fit(add_noise(clean, 0.01, seed), scene)
        assert r.converged and r.iterations <= 60, (seed, r.iterations)
        assert abs(r.material.roughness - 0.1) < 4 * r.stderr["roughness"], (seed, r.material.roughness)


def test_a_fit_left_short_of_its_optimum_is_not_converged(small_scene, monkeypatch):
    """Where solving again is not allowed (or does not get there), a fit short of its optimum is
    reported as not converged, saying why, never as converged with errors that are not its
    optimum's."""
    from pbrfit.fitting import pipeline
    from pbrfit.result import Stop
    monkeypatch.setattr(pipeline, "RESTARTS", 0)
    r = fit(render(Material.from_table("copper", 0.4), small_scene) * 0.5, small_scene, scale="exposure")
    assert not r.converged and r.status == "not converged" and r.message == Stop.SHORT_OF_OPTIMUM.message


def test_a_fit_its_own_model_puts_far_from_its_optimum_never_passes_as_identifiable(small_scene):
    """Glass under an unknown white balance, noise-free: the diffuse colour, metallic and the
    channels' scales trade almost exactly (correlations of 1.000), and the solver ends somewhere
    along that valley: once where its own Gauss-Newton model put the optimum 87 standard errors
    away (F0 0.038 for 0.08 in green, stderr 3e-5) and solving again found no lower cost; with
    GGX's peak summed from sin^2 (pbrfit.brdf.ndf_ggx), F0 0.045 / 0.039 / 0.040 at an rms of 1e-5
    of the image. Whatever it ends with on a machine, it is never a converged, identifiable fit
    more than 10 of its standard errors from the truth: the optimum, or a fit that says what
    stops it (the model's distance, or the parameters that trade; or not converged)."""
    truth = Material.from_table("glass_high", 0.1)
    r = fit(render(truth, small_scene), small_scene, scale="white-balance")
    z = np.abs(np.subtract(r.f0, truth.f0)) / np.maximum(np.asarray(r.stderr["f0"], float), 1e-12)
    honest = z.max() < 10 or not r.converged or not r.identifiable
    assert honest, (r.f0, r.stderr["f0"], r.warnings)
    if r.converged and z.max() >= 10:
        assert any("Gauss-Newton model puts its optimum" in w or "trade off" in w for w in r.warnings), r.warnings


def test_a_fit_that_solving_again_cannot_improve_keeps_its_answer_and_says_how_far(small_scene):
    """Aluminium at roughness 0.3 under an unknown exposure, noise-free: F0 and the exposure
    trade almost exactly, and the solver stops where its own Gauss-Newton model puts the optimum
    41-45 of its (rounding-sized) standard errors away; solving again from there finds no lower
    cost. The fit keeps that answer (F0 0.907 for 0.91; 0.904-0.907 as rounding moves it along
    the valley: F0 to 0.01, the valley's accuracy), converged, and says in a warning how far the
    model put the optimum, which makes it not identifiable. Another machine's rounding may stop
    it at the optimum instead: then it is within 10 standard errors, with no warning."""
    import re

    from pbrfit.fitting.pipeline import SHORT_DISTANCE

    truth = Material.from_table("aluminium", 0.3)
    r = fit(render(truth, small_scene), small_scene, scale="exposure")
    assert r.converged and np.abs(np.subtract(r.f0, truth.f0)).max() < 0.01
    short = [w for w in r.warnings if "Gauss-Newton model puts its optimum" in w]
    if short:
        assert not r.identifiable
        assert float(re.search(r"about (\d+) standard errors", short[0]).group(1)) > SHORT_DISTANCE
    else:
        z = np.abs(np.subtract(r.f0, truth.f0)) / np.asarray(r.stderr["f0"], float)
        assert z.max() < 10, (r.f0, r.stderr["f0"])

def test_a_sharp_highlight_under_noise_is_not_called_short_of_its_optimum(small_scene):
    """Gold at roughness 0.1 under 1 % noise (40 seeds): the distance to the Gauss-Newton model's
    optimum is measured in the standard errors' own (sandwich) units. In the Gauss-Newton ones
    (one pooled variance, the dim pixels') 21 of 60 such fits were put 14-80 "standard errors"
    from an optimum that solving again from there did not find (its cost the same to 1e-6), a
    warning that also made them not identifiable; in the sandwich's they lie within 1.6."""
    from pbrfit import fit_batch

    clean = render(Material.from_table("gold", 0.1), small_scene)
    results = fit_batch([add_noise(clean, 0.01, 1000 + seed) for seed in range(40)], small_scene)
    warned = [r.warnings for r in results if any("Gauss-Newton model puts its optimum" in w for w in r.warnings)]
    assert not warned, warned
    assert all(r.converged for r in results)


def test_the_distance_to_the_optimum_is_the_newton_decrement_in_noise_units():
    """On a linear least-squares problem, where Gauss-Newton is exact: at the optimum the distance
    and the step are 0; displaced by d, the step is -d and the distance sqrt(d^T J^T J d / sigma^2)
    (sigma^2 the residual variance at the point given), to float64 rounding."""
    from pbrfit.fitting.uncertainty import from_optimum
    rng = np.random.default_rng(0)
    jac = rng.normal(size=(400, 3))
    y = jac @ [0.3, 0.5, 0.7] + rng.normal(0, 0.1, 400)
    best = np.linalg.lstsq(jac, y, rcond=None)[0]
    r = jac @ best - y
    dist, step, _ = from_optimum(jac.T @ jac, jac.T @ r, np.zeros(3, bool), float(r @ r), 400)
    assert dist < 1e-6 and np.abs(step).max() < 1e-12
    d = np.array([0.01, -0.02, 0.005])
    r = jac @ (best + d) - y
    dist, step, _ = from_optimum(jac.T @ jac, jac.T @ r, np.zeros(3, bool), float(r @ r), 400)
    np.testing.assert_allclose(step, -d, rtol=1e-9)
    assert dist == pytest.approx(np.sqrt(d @ jac.T @ jac @ d / (float(r @ r) / (400 - 3))), rel=1e-9)
    assert dist > 2         # (standard errors of about 0.005: 400 residuals of noise 0.1; d is 1-4 of them)
    # a parameter held (on its bound) takes no step, and its gradient counts for nothing
    dist, step, _ = from_optimum(jac.T @ jac, jac.T @ r, np.array([False, False, True]), float(r @ r), 400)
    assert step[2] == 0 and dist > 0
    # in the sandwich's units, given its middle sum: sqrt(g^T M^-1 g), the step in the standard errors' metric
    meat = (jac * r[:, None] ** 2).T @ jac
    g = jac.T @ r
    dist, step, decrease = from_optimum(jac.T @ jac, g, np.zeros(3, bool), float(r @ r), 400, meat=meat)
    assert dist == pytest.approx(np.sqrt(g @ np.linalg.solve(meat, g)), rel=1e-9)
    assert decrease == pytest.approx(g @ np.linalg.solve(jac.T @ jac, g), rel=1e-9)

def test_a_trade_off_warning_names_the_fix_that_applies():
    """A known exposure is offered as the fix only where a camera scale is among the pairs that
    trade off (a fit without one already knows it)."""
    from pbrfit.report import warning_text
    material = warning_text("trade-off", pairs=[("albedo (red) / metallic", 0.991)])
    camera = warning_text("trade-off", pairs=[("exposure / albedo (red)", -0.995)])
    assert material.endswith("the images can hardly tell them apart: fix one of them or add lights")
    assert camera.endswith("fix one of them (e.g. a known exposure: --scale none, where the lights' intensities are "
                           "known) or add lights")

def test_result_dict_has_the_documented_keys(small_scene):
    truth = Material.from_table("copper", 0.4)
    result = fit(add_noise(render(truth, small_scene), 0.01, 3), small_scene)
    d = result.to_dict()
    for key in ("model", "geometry", "albedo", "metallic", "roughness", "alpha", "f0", "diffuse",
                "stderr", "rms", "converged", "iterations", "seconds"):
        assert key in d
    assert d["model"] == "metallic" and d["geometry"] == "schlick-ggx"
    assert d["alpha"] == pytest.approx(d["roughness"] ** 2)
    assert np.allclose(d["diffuse"], np.multiply(d["albedo"], 1 - d["metallic"]))
    assert np.allclose(d["f0"], 0.04 * (1 - d["metallic"]) + np.multiply(d["albedo"], d["metallic"]))
    json.dumps(d, allow_nan=False)  # valid JSON: no NaN or Infinity
    # noisy data: positive, finite standard errors that cover the truth within a few sigma
    se = d["stderr"]
    assert 0 < se["roughness"] < 0.01 and all(0 < s < 0.05 for s in se["f0"])
    assert abs(d["roughness"] - 0.4) < 6 * se["roughness"] + 1e-3
    assert d["rms"] > 0 and d["iterations"] > 0


def test_specular_workflow_result(small_scene):
    truth = Material.specular_workflow((0.05, 0.05, 0.05), (0.2, 0.5, 0.7), 0.3)
    result = fit(render(truth, small_scene), small_scene, model="specular")
    d = result.to_dict()
    assert d["metallic"] is None and d["model"] == "specular"
    assert np.allclose(d["f0"], truth.f0, atol=2e-3) and np.allclose(d["diffuse"], truth.albedo, atol=2e-3)
    assert d["albedo"] == d["diffuse"]


@pytest.mark.parametrize("name", ["gold", "plastic_high"])
def test_exact_smith_geometry_round_trip(name, small_scene):
    truth = Material.from_table(name, 0.45)
    image = render(truth, small_scene, geometry="smith-ggx")
    assert not np.allclose(image, render(truth, small_scene))  # the two terms differ
    result = fit(image, small_scene, model=truth.model, geometry="smith-ggx")
    assert result.geometry == "smith-ggx"
    assert np.allclose(result.f0, truth.f0, atol=2e-3)
    assert result.material.roughness == pytest.approx(0.45, abs=2e-3)


def test_mask_leaves_pixels_out(small_scene):
    truth = Material.from_table("iron", 0.3)
    image = render(truth, small_scene)
    corrupted = image.copy()
    corrupted[:, :20] = 5.0  # garbage on the left; the mask removes it
    mask = np.ones(small_scene.shape, bool)
    mask[:, :20] = False
    result = fit(corrupted, small_scene, mask=mask)
    assert np.allclose(result.f0, truth.f0, atol=2e-3)
    assert result.n_pixels == int((mask & _sphere(small_scene)).sum())


def _sphere(scene):
    from pbrfit.geometry import pixel_geometry
    return pixel_geometry(scene).mask


def test_clipped_pixels_are_left_out_and_counted(tmp_path, small_scene):
    from pbrfit import write_image
    truth = Material.from_table("gold", 0.5)
    bright = render(truth, small_scene)
    expected = int((bright[_sphere(small_scene)] >= 1.0 - 1e-5).any(-1).sum())
    assert expected > 20
    write_image(tmp_path / "g.png", bright)
    image = read_image(tmp_path / "g.png")
    result = fit(image, small_scene)
    assert result.n_clipped == pytest.approx(expected, abs=2)
    # a pixel is fitted while a channel of it is not clipped
    assert result.n_pixels == _sphere(small_scene).sum() - (image.clipped_channels.all(-1) & _sphere(small_scene)).sum()
    assert np.allclose(result.f0, truth.f0, atol=0.02)


def test_an_overexposed_red_plastic_is_fitted_from_its_unclipped_channels(tmp_path, small_scene):
    """A red plastic (albedo (0.8, 0.2, 0.1), roughness 0.3) rendered 5 times brighter than its
    brightest pixel's white and written as an 8-bit PNG clips its red over most of the sphere:
    2615 of the 3228 sphere pixels (64x64) have a clipped channel, 40 all three. Left out whole
    (the pixel-dropping fit, as pbrfit fitted it before), the 613 dim pixels gave roughness
    0.247 ± 0.075 and the albedo's standard errors 3e-4; with each clipped channel left out and
    the pixel's others fitted, 3188 pixels are fitted and roughness is 0.3001 ± 1e-4, the albedo
    (0.8001, 0.2000, 0.1000) ± (1e-4, 2e-5, 1e-5) (the exposure known; 8-bit quantisation the
    only error)."""
    import dataclasses
    import math

    from pbrfit import write_image
    truth = Material.metallic_workflow((0.8, 0.2, 0.1), 0.0, 0.3)
    clean = render(truth, small_scene)
    factor = 5.0 / float(clean.max())
    write_image(tmp_path / "red.png", clean * factor, bits=8)
    image = read_image(tmp_path / "red.png")
    d = small_scene.to_dict()
    bright = Scene.from_dict({**d, "camera": {**d["camera"], "exposure": d["camera"].get("exposure", 0.0)
                                             + math.log2(factor)}})
    sphere = _sphere(small_scene)
    some, every = (image.clipped_channels.any(-1) & sphere).sum(), (image.clipped_channels.all(-1) & sphere).sum()
    assert some > 0.7 * sphere.sum() and every < 0.05 * sphere.sum()      # red clips, green and blue mostly not
    result = fit(image, bright)
    assert result.n_clipped == some and result.n_pixels == sphere.sum() - every
    assert result.converged and abs(result.material.roughness - 0.3) < 0.005
    assert np.abs(np.subtract(result.material.albedo, truth.albedo)).max() < 0.005
    # the pixel-dropping fit: every channel of a pixel with one clipped left out
    dropped = fit(dataclasses.replace(image, clipped_channels=np.broadcast_to(image.clipped[..., None],
                                                                              image.pixels.shape)), bright)
    assert dropped.n_pixels == sphere.sum() - some and dropped.n_clipped == some
    assert result.stderr["roughness"] < 0.1 * dropped.stderr["roughness"]
    assert np.all(np.less(result.stderr["albedo"], dropped.stderr["albedo"]))


def test_a_pixel_with_one_clipped_channel_gives_its_other_two_to_the_fit(small_scene):
    """The samples of a pixel whose red channel is clipped weigh its green and blue (weights
    (0, 1, 1)); the solver fits them: its channels of nonzero weight are three per pixel less
    one per clipped channel, the result counts the pixel as fitted and clipped, the red held in
    the file (here nonsense) does not move the fit, and the standard errors of green and blue are
    those of more pixels than when the pixel is left out whole."""
    import dataclasses

    from pbrfit.fitting import Options, coarse, image_samples, scene_samples, solve
    from pbrfit.imageio import Image
    truth = Material.metallic_workflow((0.5, 0.4, 0.3), 0.0, 0.35)
    clean = render(truth, small_scene)
    noisy = clean * (1 + 0.01 * np.random.default_rng(0).standard_normal(clean.shape)).astype(np.float32)
    sphere = _sphere(small_scene)
    channels = np.zeros(clean.shape, bool)
    channels[:, :32, 0] = True                       # the red of the left half "clipped"
    channels &= sphere[..., None]
    pixels = np.where(channels, 7.0, noisy).astype(np.float32)     # and holding nonsense
    image = Image(pixels, channels.any(-1), 16, "linear", "red-clipped", channels)
    n, k = int(sphere.sum()), int(channels.sum())
    samples = image_samples(image, small_scene, seen=scene_samples(small_scene))
    assert samples.n_clipped == k and np.count_nonzero(samples.weight) == 3 * n - k
    assert np.array_equal(samples.weight[samples.weight[:, 0] == 0], np.tile([0.0, 1.0, 1.0], (k, 1)))
    sol = solve(samples.target, samples.weight, samples.incidence, coarse(n), Options())
    assert np.count_nonzero(sol.weight) == 3 * n - k
    result = fit(image, small_scene)
    assert result.n_pixels == n and result.n_clipped == k
    assert abs(result.material.roughness - 0.35) < 0.01
    assert np.abs(np.subtract(result.material.albedo, truth.albedo)).max() < 0.01
    whole = fit(dataclasses.replace(image, clipped_channels=np.broadcast_to(channels.any(-1)[..., None],
                                                                            clean.shape)), small_scene)
    assert whole.n_pixels == n - k
    assert result.stderr["albedo"][1] < 0.9 * whole.stderr["albedo"][1]
    assert result.stderr["albedo"][2] < 0.9 * whole.stderr["albedo"][2]


def test_an_array_clipped_at_its_maximum_has_its_plateau_left_out(small_scene):
    """An array (not a file read by read_image, whose clipped codes are known) clipped at 1.0:
    its pixels piled up at exactly the maximum are taken as clipped, left out and counted, with a
    warning; the highlight then no longer pulls the fit (before: a poor fit, gold's F0 0.59 and
    roughness 0.41 at 96x96, blamed on the sphere's rim). A quantised image (codes up to 200 of
    255, nothing clipped) has fewer pixels at its top code than below it: nothing is left out."""
    from pbrfit import InputWarning
    truth = Material.from_table("gold", 0.5)
    bright = render(truth, small_scene)
    clipped = np.minimum(bright, 1.0)
    at_max = int((clipped[_sphere(small_scene)] == 1.0).any(-1).sum())
    assert at_max > 20
    with pytest.warns(InputWarning, match=f"has {at_max} sphere pixels at exactly its maximum in a channel"):
        result = fit(clipped, small_scene)
    assert result.converged and result.n_clipped == at_max
    # noise-free, the rest of the sphere: the material to float32 fits' rounding (1e-3)
    assert np.abs(np.subtract(result.f0, truth.f0)).max() < 1e-3 and abs(result.material.roughness - 0.5) < 1e-3
    dim = render(Material.metallic_workflow((0.8, 0.2, 0.1), 0.0, 0.4), small_scene)
    codes = np.round(dim / dim.max() * 200) / 255
    import warnings
    with warnings.catch_warnings():
        warnings.simplefilter("error", InputWarning)
        assert fit(codes.astype(np.float32), small_scene, scale="exposure").n_clipped == 0

def test_fit_does_not_depend_on_exposure(small_scene):
    truth = Material.from_table("diamond", 0.3)
    image = render(truth, small_scene)
    dim = Scene.from_dict({**small_scene.to_dict(), "camera": {**small_scene.to_dict()["camera"], "exposure": -12}})
    result = fit(render(truth, dim), dim, model="specular")
    assert np.allclose(result.f0, truth.f0, atol=2e-3)
    assert result.rms < 1e-6 * image.max()


def test_images_of_one_scene_fit_each_in_its_own_units(small_scene):
    # a scene's shading terms are made once and kept for its next fits (unit-free; each image's
    # start puts them in its own units): a dark and a bright material, a masked image between them
    gold, dark = Material.from_table("gold", 0.35), Material.metallic_workflow((0.05, 0.04, 0.03), 0.0, 0.6)
    first = fit(render(gold, small_scene), small_scene)
    mask = np.ones(small_scene.shape, bool)
    mask[:, :20] = False
    masked = fit(render(dark, small_scene), small_scene, mask=mask)
    again = fit(render(gold, small_scene), small_scene)
    for result, truth in ((first, gold), (masked, dark), (again, gold)):
        assert np.allclose(result.f0, truth.f0, atol=2e-3)
        assert result.material.roughness == pytest.approx(truth.roughness, abs=2e-3)
    # the same answer whether the terms were made for the fit or kept (float32 round-off)
    assert np.allclose(again.f0, first.f0, atol=1e-6)


@pytest.mark.parametrize("make, message", [
    (lambda img: img[:32], "is 64x32 pixels but the scene's camera is 64x64"),
    (lambda img: np.where(np.arange(64)[:, None, None] == 30, np.nan, img), "has 64 NaN or Inf pixels"),
    (lambda img: np.zeros_like(img), "black on every usable sphere pixel: nothing to fit"),
    (lambda img: np.concatenate([img, img[..., :2]], -1), "has shape (64, 64, 5); pass (height, width, 3) RGB"),
])
def test_bad_images_are_named(small_scene, make, message):
    image = render(Material.from_table("gold", 0.5), small_scene)
    with pytest.raises(InputError) as err:
        fit(make(image), small_scene)
    assert message in str(err.value)


def test_sphere_outside_the_image_and_unknown_options(small_scene):
    away = Scene.from_dict({**small_scene.to_dict(), "sphere": {"center": [5, 0, 0], "radius": 1}})
    with pytest.raises(InputError, match="the sphere covers no pixel of the image"):
        fit(np.ones((64, 64, 3), np.float32), away)
    image = np.ones((64, 64, 3), np.float32)
    with pytest.raises(InputError, match="unknown model 'glossy'; choose one of metallic, specular"):
        fit(image, small_scene, model="glossy")
    with pytest.raises(InputError, match="unknown geometry 'beckmann'"):
        fit(image, small_scene, geometry="beckmann")


def test_the_choices_fit_and_read_image_take_are_public():
    """Every list of names that fit(), render() and read_image() choose from is a top-level name
    (loaded on first use, as the rest: ``import pbrfit`` stays free of JAX, tests/test_layout.py)."""
    import pbrfit
    from pbrfit import choices
    for name in ("MODELS", "GEOMETRIES", "FRESNELS", "SCALES", "LOSSES", "ENCODINGS"):
        assert name in pbrfit.__all__ and name in dir(pbrfit) and getattr(pbrfit, name) is getattr(choices, name)
    # and what the command line's export and calibrate-lights run
    from pbrfit import calibrate, exports
    for name, module in (("export", exports), ("load_result", exports), ("calibrate_lights", calibrate)):
        assert name in pbrfit.__all__ and getattr(pbrfit, name) is getattr(module, name)


def test_every_unknown_name_gets_the_one_message(tmp_path):
    """A name chosen from a list, wherever it is passed, is refused by the one check
    (pbrfit.choices.check): ``unknown KIND 'NAME'; choose one of A, B, ...``."""
    import jax.numpy as jnp

    from pbrfit.brdf import fresnel
    from pbrfit.exports import format_of, mitsuba_dict
    from pbrfit.fitting.options import Options
    from pbrfit.synthetic import simulate_photos
    from pbrfit.table import format_rows, reflectance_to_rgb
    cases = [
        (lambda: Options(dtype="int32"), "dtype 'int32'; choose one of float32, float64"),
        (lambda: fresnel(0.5, jnp.ones(3), "fresnell"), "fresnel 'fresnell'; choose one of schlick, f82, conductor"),
        (lambda: Material.from_table("unobtainium", 0.3), "material 'unobtainium'; choose one of water, plastic_low,"),
        (lambda: mitsuba_dict(Material.from_table("gold", 0.3), "smooth"),
         "Mitsuba BSDF 'smooth'; choose one of principled, rough"),
        (lambda: format_of("m.out", "obj"), "export format 'obj'; choose one of gltf, materialx, mitsuba, json"),
        (lambda: format_rows([], "html"), "table format 'html'; choose one of md, csv, json"),
        (lambda: reflectance_to_rgb(np.ones(81), "XYZ"),
         "colour space 'XYZ'; choose one of sRGB, ACEScg, Display P3, Rec.2020"),
        (lambda: simulate_photos(tmp_path, layout="mat"), "layout 'mat'; choose one of diligent, cse455, json"),
    ]
    for call, message in cases:
        with pytest.raises(InputError) as e:
            call()
        assert str(e.value).startswith("unknown " + message), str(e.value)


def test_unconstrained_parameter_has_no_standard_error(small_scene):
    # Lights without blue: nothing in the image says what the blue albedo is.
    data = small_scene.to_dict()
    for light in data["lights"]:
        light["color"] = [1.0, 1.0, 0.0]
    yellow = Scene.from_dict(data)
    truth = Material.metallic_workflow((0.6, 0.3, 0.2), 0.0, 0.5)
    result = fit(add_noise(render(truth, yellow), 0.01, 1), yellow)
    se = json.loads(json.dumps(result.to_dict(), allow_nan=False))["stderr"]
    assert se["albedo"][2] is None and se["diffuse"][2] is None
    assert all(0 < s < 0.05 for s in se["albedo"][:2] + [se["roughness"], se["metallic"]])
    assert "n/a" in result.summary()
    assert np.allclose(result.material.albedo[:2], truth.albedo[:2], atol=0.02)


@pytest.mark.parametrize("truth", [Material.from_table("gold", 0.35),
                                   Material.metallic_workflow((0.7, 0.2, 0.1), 0.0, 0.2)], ids=["gold", "red plastic"])
def test_a_single_fits_errors_come_from_its_solver_and_agree_with_its_jacobian(small_scene, monkeypatch, truth):
    """A single least-squares fit takes its standard errors' J^T J (float32 sums) and its
    residuals from the solver's last call, and runs no program after it; they agree with the
    float64 products of the Jacobian at the solution (what a fit runs when they will not do:
    here forced), to 1e-3 of each standard error (float32 sums of a fit's samples are off by
    about 1e-5 of J^T J's diagonal; the errors themselves are estimates good to a few percent)."""
    from pbrfit.fitting import pipeline
    image = add_noise(render(truth, small_scene), 0.01, 4)
    evaluations = []
    evaluate = pipeline.evaluate_batch
    monkeypatch.setattr(pipeline, "evaluate_batch", lambda *a, **k: evaluations.append(1) or evaluate(*a, **k))
    ours = fit(image, small_scene)
    assert evaluations == []
    monkeypatch.setattr(pipeline, "from_solver", lambda *a: None)
    jacobian = fit(image, small_scene)
    assert evaluations == [1]
    assert ours.material == jacobian.material and ours.iterations == jacobian.iterations
    for name, se in jacobian.stderr.items():
        assert np.allclose(ours.stderr[name], se, rtol=1e-3, atol=0), name
    assert ours.rms == pytest.approx(jacobian.rms, rel=1e-5)
    assert ours.warnings == jacobian.warnings and ours.poor_fit == jacobian.poor_fit


def test_float64_needs_jax_64_bit_mode_and_then_fits(tmp_path, small_scene):
    """float64 is refused with the fix named when JAX is in 32-bit mode; in 64-bit mode the
    whole fit runs in float64 and recovers the truth."""
    from pbrfit import InputError
    with pytest.raises(InputError, match=r"float64 needs JAX's 64-bit mode: set JAX_ENABLE_X64=1"):
        fit(np.zeros((64, 64, 3), np.float32), small_scene, dtype="float64")
    code = (
        "import numpy as np, pbrfit\n"
        "scene = pbrfit.default_scene(64)\n"
        "truth = pbrfit.Material.from_table('gold', 0.35)\n"
        "image = pbrfit.render(truth, scene).astype(np.float64)\n"
        "r64 = pbrfit.fit(image, scene, dtype='float64')\n"
        "print(max(np.abs(np.subtract(r64.f0, truth.f0)).max(), abs(r64.material.roughness - truth.roughness)),"
        " r64.converged, r64.material.roughness.__class__.__name__)\n")
    env = dict(os.environ, JAX_ENABLE_X64="1")
    proc = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, env=env, timeout=600)
    assert proc.returncode == 0, proc.stderr[-3000:]
    err, converged, _ = proc.stdout.split()
    # the target is a float32 render: its own rounding, not the fit's, sets the error
    assert converged == "True" and float(err) < 1e-4


def test_a_fit_stopped_by_its_step_limit_is_reported_as_not_converged(tmp_path, small_scene, capsys):
    """Never passed off as a success: the summary, the JSON and the exit code all say so."""
    from pbrfit import write_image
    from pbrfit.cli import main

    image = render(Material.from_table("gold", 0.35), small_scene)
    result = fit(image, small_scene, max_steps=1)
    assert not result.converged and result.status == "not converged"
    assert result.message == ("the solver reached its step limit (max_steps); raise it (--max-steps) or "
                              "check the scene")
    assert f"NOT CONVERGED: {result.message}" in result.summary()
    write_image(tmp_path / "gold.exr", image)
    (tmp_path / "s.json").write_text(json.dumps(small_scene.to_dict()))
    code = main(["fit", str(tmp_path / "gold.exr"), "--scene", str(tmp_path / "s.json"), "--max-steps", "1",
                 "--json", str(tmp_path / "r.json")])
    data = json.loads((tmp_path / "r.json").read_text())
    assert code == 3 and data["converged"] is False and data["status"] == "not converged"
    assert f"pbrfit: warning: the fit did not converge ({result.message})" in capsys.readouterr().err


def test_a_noise_free_fit_stops_at_its_optimum(small_scene):
    """At the optimum of a noise-free float32 image every step moves the residuals by their
    rounding; the solver once alternated between two such points until its step limit (282
    steps for this material). It must stop there instead, on the right answer."""
    truth = Material.metallic_workflow((0.8582081458771641, 1.0, 0.5815841325165052), 0.11498836648564947,
                                     0.14551861637495372)
    result = fit(render(truth, small_scene), small_scene)
    assert result.converged and result.iterations <= 30
    assert np.abs(np.subtract(result.f0, truth.f0)).max() < 1e-4
    assert abs(result.material.roughness - truth.roughness) < 1e-4


def _lecture_image(material, scene):
    """The lecture's light loop in float64 NumPy at the pixel centres of an orthographic scene
    of point lights (no LED falloff), the way the lecture writes it: ``1 - (n.h)^2`` from float64
    vectors holds every digit float32 needs."""
    from pbrfit.geometry import light_arrays, pixel_geometry

    geom, lights = pixel_geometry(scene, np.float64), light_arrays(scene)
    assert scene.camera.projection == "orthographic" and np.all(lights.is_point > 0) and lights.axis is None
    idx = np.flatnonzero(geom.mask)
    n, p = geom.normal.reshape(-1, 3)[idx], geom.position.reshape(-1, 3)[idx]
    f0, diffuse, r = (np.asarray(x, np.float64) for x in material.shading_params())
    a2, k = r ** 4, (r + 1) ** 2 / 8
    out = np.zeros((len(idx), 3))
    for position, power in zip(np.asarray(lights.vector, np.float64), np.asarray(lights.power, np.float64)):
        to = position - p
        d2 = np.sum(to * to, -1)
        l = to / np.sqrt(d2)[:, None]
        h = l + [0.0, 0.0, 1.0]
        h /= np.linalg.norm(h, axis=-1)[:, None]
        nv, nl = n[:, 2].clip(0, 1), np.sum(n * l, -1).clip(0, 1)
        nh, hv = np.sum(n * h, -1).clip(0, 1), h[:, 2].clip(0, 1)
        d = a2 / (np.pi * (nh ** 2 * (a2 - 1) + 1) ** 2)
        g = nv / (nv * (1 - k) + k) * nl / (nl * (1 - k) + k)
        f = f0 + (1 - f0) * (1 - hv[:, None]) ** 5
        specular = (d * g / np.maximum(4 * nv * nl, 1e-7))[:, None] * f
        out += ((1 - f) * diffuse / np.pi + specular) * (power / d2[:, None]) * nl[:, None]
    image = np.zeros((geom.mask.size, 3))
    image[idx] = out
    return image.reshape(*geom.mask.shape, 3)


def test_a_float32_render_and_fit_of_a_sharp_highlight_are_the_float64_lectures():
    """Gold at roughness 0.05 (alpha^2 = 6.25e-6), 96x96, against the lecture's loop in float64.
    GGX's peak from float32's n.h (rounded by 6e-8 near 1) was off by 7.5e-3 of the peak's
    radiance at a pixel, and a fit of the float64 image by 4.7e-3 in F0 and 8e-5 in roughness
    (its standard error: 9e-5); summed from the incidence's sin^2 (pbrfit.geometry.Incidence),
    7e-6, 9e-6 and 1.4e-7. The bounds leave 10x for another CPU's float32 roundings."""
    from pbrfit import default_scene

    scene = default_scene(96)
    truth = Material.from_table("gold", 0.05)
    want = _lecture_image(truth, scene)
    assert np.abs(render(truth, scene) - want).max() < 1e-4 * want.max()
    result = fit(want.astype(np.float32), scene)
    assert result.converged
    assert np.abs(np.subtract(result.f0, truth.f0)).max() < 1e-4
    assert abs(result.material.roughness - truth.roughness) < 2e-6


def test_the_fits_shading_terms_from_its_padded_incidence_are_the_renders():
    """A fit's host pads its samples and lays their cosines out with the sample axis last in one
    copy (pbrfit.fitting.schedule.padded_incidence), so that the shading terms' program does not
    transpose them: its terms are those of the incidence as pbrfit.render takes it ((N, L)), and its
    padded samples carry no light (they add nothing to any sum of the fit). The same products by
    two programs: to 1e-6 of each (a few float32 roundings, which another CPU's fusions, with or
    without fused multiply-adds, may place differently; a wrong layout is off by O(1))."""
    import jax

    from pbrfit import default_scene
    from pbrfit.fitting.samples import scene_samples
    from pbrfit.fitting.schedule import padded_incidence, shading_terms_batch
    from pbrfit.shading import shading_terms

    inc = scene_samples(default_scene(24), "float32", 2).incidence      # supersampled: 4 rays per pixel
    n = len(inc.n_dot_l) // 4
    padded = shading_terms_batch(padded_incidence([inc, inc], n, n + 3))
    want = shading_terms(inc)
    for got, ref in zip(jax.tree_util.tree_leaves(padded), jax.tree_util.tree_leaves(want)):
        got = np.asarray(got)
        assert got.shape[0] == 2 and got.shape[-1] == 4 * (n + 3)
        np.testing.assert_allclose(got[:, ..., :4 * n], np.broadcast_to(np.asarray(ref), got[:, ..., :4 * n].shape),
                                   rtol=1e-6, atol=0)
    assert not np.any(np.asarray(padded.irradiance)[..., 4 * n:]) and not np.any(
        np.asarray(padded.diffuse_basis)[..., 4 * n:])


def test_a_scenes_shading_terms_are_kept_within_their_memory_budget(monkeypatch):
    """A scene's shading terms are made once and kept for its next fits while they fit in
    KEPT_TERMS_BYTES (with the other scenes' kept, the oldest given up first); terms larger
    than that are made for each fit. (A 1024x1024 sphere's were never kept: 82 MB, over the
    old limit in samples; made again, a fit took 256-282 ms against 200-240 kept.)"""
    import jax

    from pbrfit import default_scene
    from pbrfit.aot import padded_size
    from pbrfit.fitting import pipeline
    from pbrfit.fitting.samples import scene_samples

    def scene_like(inc):            # another scene's samples of the same size (read-only, as a scene's are)
        arrays = [np.array(x) for x in inc]
        for x in arrays:
            x.flags.writeable = False
        return type(inc)(*arrays)

    base = scene_samples(default_scene(24), "float32", 1).incidence
    incs = [scene_like(base) for _ in range(4)]
    n = len(base.n_dot_l)

    def terms(inc):
        return pipeline.scene_terms(inc, n, padded_size(n + 1), np.float32)

    one = sum(x.nbytes for x in jax.tree_util.tree_leaves(terms(incs[3])))
    monkeypatch.setattr(pipeline, "KEPT_TERMS_BYTES", one // 2)          # too large to keep
    assert terms(incs[0]) is not terms(incs[0])
    monkeypatch.setattr(pipeline, "KEPT_TERMS_BYTES", 2 * one + one // 2)     # room for two
    a, b = terms(incs[0]), terms(incs[1])
    assert terms(incs[0]) is a and terms(incs[1]) is b
    terms(incs[2])                                                      # the oldest, incs[0]'s, given up
    assert terms(incs[1]) is b and terms(incs[0]) is not a


def test_solve_batch_names_the_incidence_layout_it_takes():
    """solve_batch (the fitting seam) takes its incidence as pad_samples lays it out, the
    cosines samples last; one laid out as pbrfit.render takes it ((B, N, L)) is refused with
    the layout named, where it would have broadcast (one light: an (N, N) array) or, with as
    many samples as lights, fitted wrong numbers."""
    from pbrfit import default_scene
    from pbrfit.fitting import Options
    from pbrfit.fitting.pipeline import solve_batch
    from pbrfit.fitting.samples import scene_samples

    inc = scene_samples(default_scene(24), "float32", 1).incidence
    n = len(inc.n_dot_l)
    raw = type(inc)(*(np.asarray(x)[None] for x in inc))
    with pytest.raises(ValueError, match=r"as pad_samples lays it out \(cosines \(B, L, N\)"):
        solve_batch(np.ones((1, n, 3), np.float32), np.ones((1, n, 3), np.float32), raw, np.arange(n),
                    Options("metallic", "schlick-ggx", "none", "linear", 64, 1e-4, 1e-5, "float32"))


@pytest.mark.parametrize("name, roughness", [("water", 0.1), ("glass_high", 0.3)])
def test_a_poor_metallic_fit_of_a_dielectric_suggests_the_specular_workflow(small_scene, name, roughness):
    """Water (F0 0.02) and a dense glass (0.08) fitted in the metallic workflow, whose dielectric
    F0 is 0.04: poor fits, whose cause now offers the specular workflow (which fits them: its F0
    is free) beside checking the lights and the sphere, which were all it said."""
    image = render(Material.from_table(name, roughness), small_scene)
    r = fit(image, small_scene)
    assert r.poor_fit is not None and "try --model specular (model='specular' from Python)" in r.poor_fit, r.poor_fit
    assert fit(image, small_scene, model="specular").poor_fit is None


def test_a_poor_fits_message_gives_its_cause(small_scene):
    """Water fitted in the metallic workflow is a poor fit: its JSON said status "poor fit" and
    message "converged"; the message now says it is a poor fit and why."""
    r = fit(render(Material.from_table("water", 0.1), small_scene), small_scene)
    assert r.converged and r.status == "poor fit"
    assert r.to_dict()["message"] == r.message == f"poor fit: {r.poor_fit}"


def test_held_parameters_are_not_fitted_and_the_rest_are(small_scene):
    """hold= holds parameters the user knows: a plastic (metallic 0) under an unknown exposure,
    where metallic, the albedo and the exposure trade, fitted with metallic held at 0: metallic
    is exactly 0 with no standard error, F0 exactly 0.04 (its error 0: it depends on metallic
    alone then), the albedo and exposure come back within 3 of their standard errors, which are
    smaller than the free fit's; a batch holds as a single fit does; the result and its JSON say
    what was held, and the active set's on_bounds does not list it."""
    from pbrfit import fit_batch

    truth = Material.metallic_workflow((0.6, 0.3, 0.2), 0.0, 0.4)
    image = add_noise(render(truth, small_scene) * 1.7, 0.01, 1)
    free = fit(image, small_scene, scale="exposure")
    held = fit(image, small_scene, scale="exposure", hold={"metallic": 0})
    assert held.converged and held.material.metallic == 0.0 and held.stderr["metallic"] is None
    assert held.held == {"metallic": 0.0} and held.to_dict()["held"] == {"metallic": 0.0}
    assert not held.on_bounds or "metallic" not in held.on_bounds
    np.testing.assert_allclose(held.f0, 0.04, rtol=1e-6)
    assert held.stderr["f0"] == [0.0, 0.0, 0.0]
    for i in range(3):
        assert abs(held.material.albedo[i] - truth.albedo[i]) < 3 * held.stderr["albedo"][i]
        assert held.stderr["albedo"][i] < free.stderr["albedo"][i]
    assert abs(held.exposure - 1.7) < 3 * held.stderr["exposure"] and held.stderr["exposure"] < free.stderr["exposure"]
    (batched,) = fit_batch([image], small_scene, scale="exposure", hold={"metallic": 0})
    np.testing.assert_allclose(batched.material.albedo, held.material.albedo, atol=1e-4)
    assert batched.material.metallic == 0.0
    # an RGB group, one value or three; a robust loss holds it too
    rough = fit(image, small_scene, scale="exposure", loss="huber", hold={"roughness": 0.4, "albedo": (0.6, 0.3, 0.2)})
    assert rough.material.roughness == pytest.approx(0.4) and rough.material.albedo == pytest.approx((0.6, 0.3, 0.2))
    assert rough.stderr["roughness"] is None and rough.stderr["albedo"] == [None] * 3
    assert abs(rough.exposure - 1.7) < 0.02


@pytest.mark.parametrize("hold, message", [
    ({"f0": 0.04}, "'f0' is not a parameter of the metallic workflow; hold one of albedo, metallic, roughness"),
    ({"metallic": 2}, "hold metallic = 2 is outside its range [0, 1]; pass a value within it"),
    ({"albedo": (0.5, 0.5)}, "hold albedo: give one number or 3 (got (0.5, 0.5))"),
    ({"albedo": 0.5, "metallic": 0, "roughness": 0.3}, "hold leaves no parameter to fit")])
def test_a_bad_hold_is_refused_by_name(small_scene, hold, message):
    with pytest.raises(InputError) as e:
        fit(render(Material.from_table("gold", 0.3), small_scene), small_scene, hold=hold)
    assert message in str(e.value)


def test_a_held_f0_of_the_specular_workflow_has_no_standard_error(small_scene):
    """The specular workflow's F0 is a parameter: held, it has no standard error (it said 0.0,
    as if measured exactly), as the metallic workflow's held albedo has none; the report says
    "(held)"."""
    truth = Material.specular_workflow((0.04, 0.04, 0.04), (0.6, 0.3, 0.2), 0.4)
    r = fit(add_noise(render(truth, small_scene), 0.01, 2), small_scene, model="specular", hold={"f0": 0.04})
    assert r.stderr["f0"] == [None] * 3 and all(e > 0 for e in r.stderr["diffuse"])
    np.testing.assert_allclose(r.f0, 0.04, rtol=1e-12)         # the value held, not its float32 rounding
    assert "f0          0.0400 (held)  0.0400 (held)  0.0400 (held)" in r.summary()


@pytest.mark.parametrize("loss", ["huber", "cauchy"])
def test_a_robust_fit_that_sets_its_outliers_aside_is_no_poor_fit(small_scene, loss):
    """2 % of the pixels three times too bright (specks, dust in the light): the robust losses
    set them aside and recover the material (roughness 0.3499 for 0.35, albedo within 4e-4),
    but the diagnosis weighed the residual as sampled, the outliers in full (relative RMS
    0.26), and called the fit poor, telling the user to check lights that were right. It weighs
    it as the fit did now. The linear loss, which fits the specks, is still a poor fit."""
    plastic = Material.metallic_workflow((0.8, 0.3, 0.2), 0.0, 0.35)
    image = np.asarray(add_noise(render(plastic, small_scene), 0.01, 0))
    rng = np.random.default_rng(0)
    image = np.where((rng.random(image.shape[:2]) < 0.02)[..., None], 3.0 * image, image)
    r = fit(image, small_scene, loss=loss)
    assert r.status == "converged" and r.poor_fit is None, r.message
    assert abs(r.material.roughness - 0.35) < 2e-3 and np.allclose(r.material.albedo, (0.8, 0.3, 0.2), atol=3e-3)
    assert fit(image, small_scene).status == "poor fit"


def test_a_fit_says_how_its_residual_compares_with_the_images_noise():
    """The residual of a fit of a render with noise (1 % and 3 % of each pixel, 256x256) is the
    noise: its ratio to the noise measured from the image alone is 0.98-0.99 here; 0.8-1.25
    allows for the estimate's scatter and the shading's curvature in the second differences (a
    64x64 gold measures 0.2-0.5: its lobe bends more per pixel than its noise). A noise-free
    render's residual is float32 rounding: no ratio. A model that misses part of the image (a
    constant glow of 2 % of the peak added) is flagged, and the report says so."""
    from pbrfit import default_scene
    scene = default_scene(256)
    plastic = Material.metallic_workflow((0.8, 0.3, 0.2), 0.0, 0.35)
    clean = np.asarray(render(plastic, scene))
    assert fit(clean, scene).noise_ratio is None
    for noise in (0.01, 0.03):
        r = fit(add_noise(clean, noise, 1), scene)
        assert 0.8 < r.noise_ratio < 1.25, (noise, r.noise_ratio)
        assert "the model explains all but the noise" in r.summary()
    sphere = clean.sum(-1) > 0
    glow = np.where(sphere[..., None], clean + 0.02 * clean.max(), 0.0)
    r = fit(add_noise(glow, 0.01, 1).astype(np.float32), scene)
    assert r.status == "converged" and r.noise_ratio > 2.0, (r.status, r.noise_ratio)
    assert "the model misses something the images hold" in r.summary()
    assert r.to_dict()["noise_ratio"] == r.noise_ratio


def test_a_mask_of_weights_is_refused_not_cast_to_bool(small_scene):
    """A float mask of 0.5 weights became all True (every pixel fitted at full weight); a mask
    of numbers all 0 or 1 is still a mask."""
    image = render(Material.metallic_workflow((0.8, 0.3, 0.2), 0.0, 0.35), small_scene)
    h, w = small_scene.shape
    with pytest.raises(InputError, match=r"^a mask is boolean \(True: fit the pixel\), got float64 values such as "
                                         r"0\.5; pass mask > 0\.5 \(pbrfit has no per-pixel weights\)$"):
        fit(image, small_scene, mask=np.full((h, w), 0.5))
    half = np.zeros((h, w))
    half[:, w // 2:] = 1
    assert fit(image, small_scene, mask=half).n_pixels == fit(image, small_scene, mask=half > 0).n_pixels
