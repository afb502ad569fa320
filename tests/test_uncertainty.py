"""Standard errors: the sandwich covariance's formula, and what its errors cover over repeated
noisy renders."""

import numpy as np
import pytest

from pbrfit import Material, fit_batch, render
from pbrfit.fitting.uncertainty import standard_errors

#: Noisy renders per Monte Carlo case. The rms of 40 standard normal z's lies within
#: [0.67, 1.35] with probability 0.999 (chi-squared with 40 degrees of freedom); the tests allow
#: [0.6, 1.5]. The noise is NumPy's seeded PCG64, the same on every machine, and a fit's
#: float32 rounding moves a z by ~1e-4: the check does not depend on the machine.
REPEATS = 40


def _noisy(clean, kind, seed):
    """``clean`` plus Gaussian noise: ``"proportional"`` 3 % of each pixel (a camera's shot noise
    grows with the signal; the highlight is the noisiest), ``"even"`` 1 % of the image's mean on
    every pixel."""
    rng = np.random.default_rng(seed)
    sd = 0.03 * clean if kind == "proportional" else 0.01 * clean.mean()
    return (clean + sd * rng.standard_normal(clean.shape)).astype(np.float32)


@pytest.mark.parametrize("roughness, kind, scale", [(0.35, "proportional", "none"), (0.35, "proportional", "exposure"),
                                                    (0.35, "even", "none"), (0.1, "proportional", "none")])
def test_the_roughness_error_of_a_metal_is_covered_by_its_standard_error(small_scene, roughness, kind, scale):
    """Gold's roughness over 40 noisy renders: its errors divided by their standard errors have
    an rms near 1 (measured 1.00, 0.89, 0.90 and 1.07 for the four cases), whether the noise grows
    with the signal or is the same everywhere, with the exposure fitted (whose errors come from the
    Jacobian on the host, not from the solver), and for a sharp highlight (roughness 0.1), where a
    few pixels decide the roughness. Under proportional noise the Gauss-Newton errors (one pooled
    variance) gave an rms of 8.1 (lights known), 7.7 (exposure fitted) and 98 (roughness 0.1):
    the highlight that decides the roughness is the noisiest part of the image, and the pooled
    variance is mostly the dim diffuse pixels'. The sandwich weighted by the squared residuals
    alone gave 2.9 at roughness 0.1: a pixel that decides a parameter leaves a small residual by
    deciding it (its leverage, up to 0.96 there)."""
    truth = Material.from_table("gold", roughness)
    clean = np.asarray(render(truth, small_scene))
    results = fit_batch([_noisy(clean, kind, seed) for seed in range(REPEATS)], small_scene, scale=scale)
    # (under an unknown exposure a metal's albedo and the exposure are one product: 3-5 of the 40
    # fits end with the albedo's bounds still changing, and are reported as not converged)
    converged = [r for r in results if r.converged]
    assert len(converged) >= (30 if scale == "exposure" else REPEATS)
    z = np.array([(r.material.roughness - truth.roughness) / r.stderr["roughness"] for r in converged])
    rms = float(np.sqrt(np.mean(z ** 2)))
    assert 0.6 < rms < 1.5, (rms, z)
    assert 0.45 < np.mean(np.abs(z) < 1) < 0.9, z     # 68 % expected; 0.45-0.9 is 3 sd of 40 draws


@pytest.mark.parametrize("material, loss", [(("gold", None), "linear"), (((0.8, 0.35, 0.2), 0.5), "huber")])
def test_free_parameters_beside_held_ones_and_robust_fits_are_covered(small_scene, material, loss):
    """Over 80 noisy renders, error / standard error has an rms near 1 for the parameters a fit
    leaves free, in two cases where it was not:

    * gold (metallic workflow), in the fits (69 of 80) that hold its red albedo and metallic on
      their bound 1: its green and blue albedo's errors were taken with every parameter free,
      rms 1.56 and 1.30 (taken with the held ones held, as the fit holds them: 0.96, 0.94);
    * a half metal under the Huber loss: the sandwich's bread was the reweighted ``J^T J``, and
      the highlight's pixels beyond Huber's threshold count only across their residual in the
      loss's Hessian (rms 1.25-1.87 for albedo, F0 and roughness; 0.94-0.98 with that bread).

    The rms of 80 (or the held fits') standard normal z's lies within [0.75, 1.26] with
    probability 0.999; the test allows [0.7, 1.35]."""
    if material[1] is None:
        truth = Material.from_table(material[0], 0.35)
        names = [("albedo", 1), ("albedo", 2), ("f0", 2)]
    else:
        truth = Material.metallic_workflow(*material, 0.3)
        names = [("albedo", 0), ("albedo", 1), ("f0", 0)]
    clean = np.asarray(render(truth, small_scene))
    results = fit_batch([_noisy(clean, "proportional", seed) for seed in range(2 * REPEATS)], small_scene, loss=loss)
    assert all(r.converged for r in results)
    if loss == "linear":
        results = [r for r in results if r.on_bounds]
        assert len(results) > REPEATS, len(results)
    rms = {}
    for group, i in names:
        z = [(getattr(r.material, group)[i] - getattr(truth, group)[i]) / r.stderr[group][i] for r in results]
        rms[f"{group}[{i}]"] = float(np.sqrt(np.mean(np.square(z))))
    z = [(r.material.roughness - truth.roughness) / r.stderr["roughness"] for r in results]
    rms["roughness"] = float(np.sqrt(np.mean(np.square(z))))
    assert all(0.7 < v < 1.35 for v in rms.values()), rms


def test_the_standard_errors_are_the_sandwich_of_the_jacobian_and_the_residuals():
    """On a made-up Jacobian and residuals, each standard error is the square root of the
    diagonal of ``(J^T J)^-1 (sum w_i J_i^T J_i) (J^T J)^-1``, to float64 rounding (HC3 as
    MacKinnon and White define it, no ``n / (n - P)``; the weights ``w_i`` are the caller's);
    without the middle sum, of the Gauss-Newton ``sigma^2 (J^T J)^-1``."""
    rng = np.random.default_rng(1)
    n, names = 600, 5           # the metallic workflow: albedo (3), metallic, roughness
    jac = rng.normal(size=(n, names)) * [1.0, 2.0, 0.5, 3.0, 10.0]
    r = rng.normal(size=n) * np.linspace(0.1, 3.0, n)       # noise growing along the samples
    jtj, meat = jac.T @ jac, (jac * r[:, None]).T @ (jac * r[:, None])
    p = np.array([0.5, 0.4, 0.3, 0.2, 0.6])
    shading = (np.zeros((3, names)), np.zeros((3, names)))
    inv = np.linalg.inv(jtj)
    sandwich = inv @ meat @ inv
    gauss_newton = float(r @ r) / (n - names) * inv
    for meat_given, cov in ((meat, sandwich), (None, gauss_newton)):
        se, _, _ = standard_errors("metallic", "none", p, np.ones(3), jtj, float(r @ r), n, shading, meat=meat_given)
        got = [*se["albedo"], se["metallic"], se["roughness"]]
        np.testing.assert_allclose(got, np.sqrt(np.diag(cov)), rtol=1e-10)
        assert se["alpha"] == pytest.approx(2 * p[-1] * np.sqrt(cov[-1, -1]), rel=1e-10)
    # the noise grows along the samples: the two differ, so the test tells them apart
    assert np.abs(np.sqrt(np.diag(sandwich) / np.diag(gauss_newton)) - 1).max() > 0.05


def test_a_fit_in_parts_has_the_standard_errors_of_a_fit_in_one(monkeypatch):
    """A fit of more samples than a part holds (a large image, a dense set: more than
    SUMS_CHUNK) takes the sandwich's middle sum from one pass over its parts after the solver's,
    not from each step's: its standard errors are those of the same fit in one part, to float32's
    rounding of the sums (1e-3), and so is the material (1e-4)."""
    import jax

    import pbrfit
    from pbrfit import aot
    from pbrfit.fitting import lm, objective

    if aot.enabled():       # (kept programs are loaded, not traced: they would not see the parts)
        aot.disable()
    scene = pbrfit.default_scene(40)        # (a size no other test fits: its programs are its own)
    image = _noisy(np.asarray(render(Material.from_table("gold", 0.3), scene)), "proportional", 0)
    whole = pbrfit.fit(image, scene)
    in_one = []
    monkeypatch.setattr(objective, "SUMS_CHUNK", 256)
    monkeypatch.setattr(lm, "meat_in_one_pass", lambda *a: in_one.append(objective.meat_in_one_pass(*a)) or in_one[-1])
    jax.clear_caches()                      # (the programs traced again, in parts)
    try:
        parts = pbrfit.fit(image, scene)
    finally:
        monkeypatch.undo()
        jax.clear_caches()
    assert in_one and not any(in_one)       # (traced in parts)
    assert whole.converged and parts.converged
    for name, se in whole.stderr.items():
        se, got = np.asarray(se), np.asarray(parts.stderr[name])
        assert np.all(np.abs(got - se) <= 1e-3 * se), (name, got, se)
    assert abs(parts.material.roughness - whole.material.roughness) < 1e-4


def test_parameters_singular_only_on_their_bounds_leave_the_others_their_standard_errors(small_scene):
    """A white metal: albedo 1 and metallic 1 move F0 alike (``J^T J`` singular in them), and the
    box alone pins them, on their upper bounds. The roughness, the one parameter left free, keeps
    its standard error (it was n/a, with a warning that the parameters are not identifiable and
    ``--strict`` failing); the held ones have none."""
    from pbrfit import fit

    truth = Material.metallic_workflow((1.0, 1.0, 1.0), 1.0, 0.35)
    r = fit(render(truth, small_scene), small_scene)
    assert r.converged and r.identifiable and not r.warnings, r.warnings
    assert set(r.on_bounds) == {"albedo_r", "albedo_g", "albedo_b", "metallic"}
    assert r.material.roughness == pytest.approx(0.35, abs=1e-4)
    assert r.stderr["roughness"] is not None and r.stderr["roughness"] < 1e-3
    assert r.stderr["metallic"] is None and r.stderr["albedo"] == [None] * 3


def test_a_highlight_sharper_than_the_smoothest_fit_says_so(small_scene):
    """Gold at roughness 0.02, below the fit's lowest (0.0316, alpha 1e-3): the roughness is held
    on that bound, and the result says so instead of that the images show no clear highlight
    (from a standard error of 1.24 taken as if the roughness were free); it has no standard
    error, and the others are taken with it held."""
    from pbrfit import fit

    r = fit(render(Material.from_table("gold", 0.02), small_scene), small_scene)
    assert r.on_bounds["roughness"] == "lower" and r.stderr["roughness"] is None
    assert any("held at its lower bound 0.0316" in w for w in r.warnings), r.warnings
    assert not any("no clear highlight" in w for w in r.warnings), r.warnings
    assert max(r.stderr["f0"][1:]) < 1e-3         # green and blue F0: as well determined as the rest of gold's


def test_held_parameters_take_no_part_in_the_leverages(small_scene):
    """A half metal at roughness 0.1 under an unknown exposure, its roughness held at the truth
    (hold=), 60 renders with noise of 2 % of each pixel: the sandwich's leverages were taken
    over every column of the Jacobian, the held roughness's too, which raised those of the
    highlight's pixels (the ones that decide the roughness) and the others' errors with them:
    their scatter was 0.46-0.50 of their standard errors; with the leverages of the parameters
    solved for, 0.76-0.90. A parameter held on a bound of its box counts no more than one the
    user holds: the sums of the solver's program and of the host's Jacobian both leave them out.
    And gold under an unknown exposure, its red albedo held on its bound 1: the trade-off test
    took the correlations with every parameter free, "albedo (red) / albedo (green) +1.000",
    and called the fit unidentifiable where the green albedo's error (taken with the red held)
    is 0.002."""
    truth = Material.metallic_workflow((0.9, 0.6, 0.3), 0.5, 0.1)
    clean = np.asarray(render(truth, small_scene))
    images = [clean * (1 + 0.02 * np.random.default_rng(100 + s).standard_normal(clean.shape)).astype(np.float32)
              for s in range(60)]
    results = fit_batch(images, small_scene, scale="exposure", hold={"roughness": 0.1})
    est = np.array([[r.exposure, r.material.albedo[1], r.material.metallic] for r in results])
    se = np.array([[r.stderr["exposure"], r.stderr["albedo"][1], r.stderr["metallic"]] for r in results], float)
    ratio = est.std(0, ddof=1) / np.sqrt(np.mean(se ** 2, 0))
    assert np.all((ratio > 0.65) & (ratio < 1.5)), ratio       # 60 draws: a ratio within 0.8-1.2, 2 sd
    gold = np.asarray(render(Material.from_table("gold", 0.3), small_scene)) * 1.3
    r = fit_batch([gold * (1 + 0.01 * np.random.default_rng(5).standard_normal(gold.shape)).astype(np.float32)],
                  small_scene, scale="exposure")[0]
    assert r.on_bounds == {"albedo_r": "upper"} and r.stderr["albedo"][1] < 0.01, (r.on_bounds, r.stderr)
    assert not any("trade off" in w for w in r.warnings), r.warnings
