"""The solver's linear algebra (pbrfit/fitting/solver.py, objective.py): the normal equations
and their damped step, Householder QR and its damped step, written out in JAX, against NumPy's
float64 LAPACK."""

import numpy as np
import pytest

jnp = pytest.importorskip("jax.numpy")

from pbrfit.fitting.solver import householder, solve_upper  # noqa: E402


def _problem(m=3000, n=5, seed=0):
    rng = np.random.default_rng(seed)
    a = rng.normal(size=(m, n)) * np.array([1.0, 50.0, 1e-2, 3.0, 1e3])[:n]   # columns of unlike size
    b = a @ rng.normal(size=n) + 1e-3 * rng.normal(size=m)
    return a, b


def test_householder_gives_r_and_qtb_of_lapack():
    a, b = _problem()
    r, qtb = householder(jnp.asarray(a.T, jnp.float32), jnp.asarray(b, jnp.float32))
    q0, r0 = np.linalg.qr(a)
    sign = np.sign(np.diag(r0)) * np.sign(np.diag(r))       # R is unique up to row signs
    assert np.allclose(np.triu(np.asarray(r)), np.asarray(r), atol=0)
    assert np.allclose(sign[:, None] * np.asarray(r), r0, rtol=1e-5, atol=1e-5 * np.abs(r0).max())
    assert np.allclose(sign * np.asarray(qtb), q0.T @ b, rtol=1e-4, atol=1e-5 * np.abs(q0.T @ b).max())


@pytest.mark.parametrize("n", [5, 7, 10])
def test_the_small_positive_definite_solve_is_numpys(n):
    """spd_solve (Gauss-Jordan on the diagonal pivots, the damped steps' and the maps' solve)
    against NumPy's float64 solve, for a vector and a matrix right-hand side (the maps invert
    with it), on unit-diagonal systems of condition ~1e3 as the damped steps solve them: float32
    loses ~cond * 1e-7 relative, so 1e-3 of the solution's size is rounding."""
    from pbrfit.fitting.objective import spd_solve
    rng = np.random.default_rng(n)
    q, _ = np.linalg.qr(rng.normal(size=(n, n)))
    a = q @ np.diag(np.geomspace(1.0, 1e-3, n)) @ q.T
    a /= np.sqrt(np.outer(np.diag(a), np.diag(a)))
    for b in (rng.normal(size=n), np.eye(n)):
        x = np.asarray(spd_solve(jnp.asarray(a, jnp.float32), jnp.asarray(b, jnp.float32)))
        want = np.linalg.solve(a, b)
        assert x.shape == want.shape
        assert np.abs(x - want).max() < 1e-3 * np.abs(want).max()


@pytest.mark.parametrize("lam", [1e-6, 1.0, 1e4])
def test_the_damped_step_is_the_regularised_least_squares_solution(lam):
    """[R; sqrt(lambda) I] d = [Q^T b; 0], what the solver's step solves, is the minimiser of
    |A d - b|^2 + lambda |d|^2, also with a parameter held fixed (its column all zero: the
    solver ignores its component, which is rounding divided by sqrt(lambda))."""
    a, b = _problem()
    a[:, 2] = 0.0
    n = a.shape[1]
    r, qtb = householder(jnp.asarray(a.T, jnp.float32), jnp.asarray(b, jnp.float32))
    damped = jnp.concatenate([r, np.sqrt(lam) * jnp.eye(n)]).T
    r2, qtb2 = householder(damped, jnp.concatenate([qtb, jnp.zeros(n)]))
    d = np.asarray(solve_upper(r2, qtb2))
    expected = np.linalg.solve(a.T @ a + lam * np.eye(n), a.T @ b)
    free = [0, 1, 3, 4]
    assert np.allclose(d[free], expected[free], rtol=1e-4, atol=1e-6 * np.abs(expected).max())


@pytest.mark.parametrize("lam", [1e-6, 1.0, 1e4])
def test_the_normal_equations_step_is_the_regularised_least_squares_solution(lam):
    """The default step, (J^T J + lambda I) d = -J^T r by equilibrated Gauss-Jordan
    elimination in float32, is the same minimiser, columns of unlike size (1e-2 to 1e3: J^T J
    spans 10 orders of magnitude) and a held parameter included."""
    from pbrfit.fitting.solver import NormalDampedNewton, NormalEquations

    a, b = _problem()
    a[:, 2] = 0.0
    f32 = lambda x: jnp.asarray(x, jnp.float32)  # noqa: E731
    d, _ = NormalDampedNewton().step(f32(1 / lam), NormalEquations(f32(a.T @ a), f32(-a.T @ b)))
    expected = np.linalg.solve(a.T @ a + lam * np.eye(a.shape[1]), a.T @ b)
    assert np.allclose(np.asarray(d), expected, rtol=1e-4, atol=1e-6 * np.abs(expected).max())
    assert float(d[2]) == 0.0


def _fit_inputs(scene, material, supersample=1):
    """(target, weight, terms) of a fit of ``material`` rendered in ``scene``, in its solver's
    layout (targets (3, N), sample axis last)."""
    import jax

    from pbrfit import render
    from pbrfit.aot import padded_size
    from pbrfit.fitting.samples import image_samples, scene_samples
    from pbrfit.fitting.schedule import pad_samples
    from pbrfit.shading import shading_terms_samples_last

    seen = scene_samples(scene, "float32", supersample)
    s = image_samples(render(material, scene) * 1.1, scene, seen=seen)
    # padded as a fit pads them: a sample count that halves into parts
    target, weight, inc = jax.tree_util.tree_map(lambda x: x[0], pad_samples(
        [(s.target, s.weight, s.incidence)], padded_size(len(s.target)), 1))
    return jnp.asarray(target.T), jnp.asarray(weight.T), shading_terms_samples_last(inc)


#: A point of each model where the normal equations are compared (the colours off their bounds).
_POINTS = {"metallic": [0.9, 0.6, 0.4, 0.7, 0.45], "specular": [0.8, 0.5, 0.3, 0.1, 0.2, 0.3, 0.45],
           "specular-f82": [0.8, 0.5, 0.3, 0.7, 0.8, 0.9, 0.1, 0.2, 0.3, 0.45],
           "specular-conductor": [0.8, 0.5, 0.3, 0.7, 0.8, 0.9, 0.1, 0.2, 0.3, 0.45]}


@pytest.mark.parametrize("scale, supersample, chunk, model", [
    ("none", 1, 1 << 18, "metallic"), ("none", 1, 64, "metallic"), ("none", 2, 64, "metallic"),
    ("none", 2, 64, "specular"), ("white-balance", 1, 64, "metallic"), ("exposure", 1, 64, "metallic"),
    ("exposure", 2, 64, "specular"), ("none", 2, 64, "specular-f82"),
    ("none", 1, 64, "specular-conductor")])
def test_normal_equations_are_those_of_the_jacobian(scale, supersample, chunk, model):
    """J^T J and J^T r summed part by part, and the residuals put together from the parts (a
    few samples at a time, never the whole Jacobian; supersampled rays with their pixels; a
    fitted camera scale, which couples every sample, in one part; the F82 and conductor
    models, whose Fresnel parameters come first; under Schlick's curve, with or without a camera
    scale, from the render's bases rather than from tangents) equal those of the whole Jacobian in float64, to
    float32's rounding of ~10^3 samples' sums (1e-5 of the largest entry; the residuals to
    1e-6). So does the sandwich's middle sum, its leverages from float32's (J^T J)^-1, in parts
    as in one (1e-4 of its largest entry; 3e-2 for the conductor, whose blue k at this point is
    seen 1e-4 as strongly as the rest: its tangents' float32 rounding, 3e-6 of the largest,
    weighs 1e8 in (J^T J)^-1, and a part's leverages moved 9e-4). With a camera scale, a fit
    takes that from its Jacobian in float64 (J^T J's condition number 1e9 here)."""
    import jax

    import pbrfit
    from pbrfit.fitting.objective import normal_equations, residuals, sandwich_weights

    scene = pbrfit.default_scene(24)
    args = _fit_inputs(scene, pbrfit.Material.from_table("copper", 0.3), supersample)
    q = jnp.asarray(_POINTS[model], jnp.float32)
    jtj, jtr, res, meat = normal_equations(q, args, model, "schlick-ggx", scale, chunk=chunk, meat=True)
    jac = np.asarray(jax.jacfwd(lambda y: residuals(y, args, model, "schlick-ggx", scale))(q),
                     np.float64).reshape(-1, len(q))
    r = np.asarray(residuals(q, args, model, "schlick-ggx", scale), np.float64).ravel()
    assert np.allclose(np.asarray(jtj), jac.T @ jac, rtol=1e-5, atol=1e-5 * np.abs(jac.T @ jac).max())
    assert np.allclose(np.asarray(jtr), jac.T @ r, rtol=1e-5, atol=1e-5 * np.abs(jac.T @ r).max())
    assert np.allclose(np.asarray(res, np.float64).ravel(), r, rtol=1e-6, atol=1e-6 * np.abs(r).max())
    leverage = np.einsum("ip,pq,iq->i", jac, np.linalg.inv(jac.T @ jac), jac)
    want = (jac * sandwich_weights(r, leverage)[:, None]).T @ jac
    assert leverage.max() > 0.05        # (a 24x24 image: some samples weigh in)
    if scale == "none":
        tol = 3e-2 if model == "specular-conductor" else 1e-4
        assert np.allclose(np.asarray(meat), want, rtol=tol, atol=tol * np.abs(want).max())


@pytest.mark.parametrize("scale", ["none", "white-balance"])
def test_the_gram_in_parts_is_that_of_the_jacobian(scale):
    """A dense set's J^T J, summed from float32 parts of GRAM_PART samples (never the whole
    Jacobian, and scaled by the image's unit squared), equals the float64 product of the
    Jacobian's columns that a small set takes, to float32's rounding of a part's ~10^4 terms
    (each entry scaled by its columns' norms: 3e-7 and 8e-7 measured, sqrt(10^4) x 6e-8 a
    random walk's; a part left out or counted twice is off by ~0.1), and so is what a robust
    loss's bread lacks along each sample's residual. So is the sandwich's middle
    sum, to 1e-5 of its diagonal, where J^T J's float32 inverse is good enough for its leverages
    (no camera scale: scaled condition number 20; 1e8 with the white balance, whose dense fit
    multiplies its Jacobian out on the host instead)."""
    import pbrfit
    from pbrfit.fitting.objective import GRAM_PART, evaluate, evaluate_gram, sandwich_weights
    from pbrfit.fitting.uncertainty import gram, summed_gram

    args = _fit_inputs(pbrfit.default_scene(128), pbrfit.Material.from_table("copper", 0.3))
    assert args[0].shape[-1] >= 2 * GRAM_PART      # at least two parts
    p, unit = jnp.asarray([0.9, 0.6, 0.4, 0.7, 0.45], jnp.float32), jnp.float32(2.5)
    opts = dict(model="metallic", geometry="schlick-ggx", scale=scale)
    n = args[0].shape[-1]
    bend = np.where(np.arange(n) % 3 == 0, 0.0, np.linspace(0, 1, n)).astype(np.float32)   # a robust loss's
    keep = np.ones(5 + 3 * (scale != "none"), bool)
    _, _, parts, meat_parts, bend_parts, *_ = (np.asarray(x) for x in evaluate_gram(p, *args, unit, bend, keep,
                                                                                       **opts))
    _, r, jac, *_ = (np.asarray(x, np.float64) for x in evaluate(p, *args, unit, **opts))
    want = gram(jac)
    got = summed_gram(parts)
    assert len(parts) >= args[0].shape[-1] // GRAM_PART and got.shape == (5 + 3 * (scale != "none"),) * 2
    d = np.sqrt(np.diag(want))
    assert np.abs((got - want) / np.outer(d, d)).max() < 1e-5
    # what the robust bread lacks: each sample's J_i^T r_i (its three channels' rows), weighed by bend / |r_i|^2
    res = (r.T * np.asarray(args[1])).ravel()
    along = (jac * res[:, None]).reshape(3, n, -1).sum(0)
    norm2 = np.square(res).reshape(3, n).sum(0)
    lack = (along * np.where(norm2 > 0, bend / np.where(norm2 > 0, norm2, 1), 0)[:, None]).T @ along
    assert np.abs((summed_gram(bend_parts) - lack) / np.outer(d, d)).max() < 1e-5
    if scale == "none":
        leverage = np.einsum("ip,pq,iq->i", jac, np.linalg.inv(want), jac)
        meat = (jac * sandwich_weights(res, leverage)[:, None]).T @ jac
        m = np.sqrt(np.diag(meat))
        assert np.abs((summed_gram(meat_parts) - meat) / np.outer(m, m)).max() < 1e-5


@pytest.mark.parametrize("material, scale", [(("gold", 0.35), "none"), (("copper", 0.4), "white-balance")])
def test_a_dense_fits_standard_errors_are_those_of_float64_products(material, scale, monkeypatch):
    """A fit of more than GRAM_WHOLE samples takes J^T J from float32 parts: its standard errors
    are within 1e-3 of those from the float64 products of its Jacobian (what a smaller fit
    takes) where J^T J is well conditioned (gold, lights known: condition ~130), and equal
    where it is not (copper under an unknown white balance, condition ~4e7: float32 parts there
    were 100 % off, and the fit takes its Jacobian instead)."""
    import pbrfit
    from pbrfit.fitting import pipeline
    from pbrfit.fitting.options import Options
    from pbrfit.fitting.samples import coarse, image_samples
    from pbrfit.synthetic import add_noise

    scene = pbrfit.default_scene(320)
    # noisy: the sandwich weighs each sample by its squared residual, which must be the noise's
    # (the same in both programs), not float32 rounding (which two programs may round differently)
    s = image_samples(add_noise(np.asarray(pbrfit.render(pbrfit.Material.from_table(*material), scene)), 0.01, 0),
                      scene)
    assert len(s.target) > pipeline.GRAM_WHOLE
    options = Options("metallic", scale=scale)

    def errors():
        sol = pipeline.solve(s.target, s.weight, s.incidence, coarse(len(s.target)), options)
        se = pipeline.to_result(sol, options, n_clipped=0, seconds=0.0).stderr
        return np.array([se["roughness"], *se["f0"], *se["albedo"], se["metallic"]], np.float64)
    parts = errors()
    monkeypatch.setattr(pipeline, "GRAM_WHOLE", len(s.target))
    products = errors()
    assert np.all(np.isfinite(parts)) and np.all(parts > 0)
    assert np.allclose(parts, products, rtol=1e-3 if scale == "none" else 1e-9)


def _benchmark_module():
    """experiments/benchmark.py, imported by path (experiments/ is no package)."""
    import importlib.util

    from conftest import REPO
    spec = importlib.util.spec_from_file_location("benchmark", REPO / "experiments" / "benchmark.py")
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


@pytest.mark.parametrize("p", [[1.0, 0.71, 0.29, 1.0, 0.35], [0.8, 0.35, 0.2, 0.3, 0.27], [0.9, 0.6, 0.4, 0.7, 0.05],
                               [0.2, 0.3, 0.4, 0.0, 1.0], [0.9, 0.6, 0.4, 1.0, 0.02]])
def test_the_benchmarks_numpy_model_is_pbrfits(p):
    """The SciPy baseline of experiments/benchmark.py fits its own NumPy copy of the lecture's
    model (``numpy_render``): it renders what pbrfit's renderer does at the same samples, within
    1e-5 of each value. pbrfit renders in float32, the copy in float64: 5e-7 measured (a few
    float32 roundings of a light sum), so 1e-5 leaves 20x for another CPU's, while a term of the
    model written otherwise (k_IBL for k_direct, kD without 1 - F, alpha without its floor at
    roughness 0.02) moves values by 1e-2 or more. The copy's ``n.h`` is taken in float64 from the
    incidence's ``sin^2`` of the half vector, which is the sample pbrfit renders: its float32 cosine
    costs the lecture's NDF form 1.5e-3 at roughness 0.05 (the cancellation brdf.ndf_ggx avoids)."""
    import pbrfit
    from pbrfit.shading import radiance_at

    bench = _benchmark_module()
    _, inc = bench.samples(pbrfit.default_scene(64))
    cos = [np.asarray(x, np.float64) for x in (inc.n_dot_v, inc.n_dot_l, inc.n_dot_h, inc.h_dot_v)]
    cos[2] = np.sqrt(1.0 - np.asarray(inc.sin2_h, np.float64))
    want = bench.numpy_render(np.array(p), *cos, np.asarray(inc.radiance, np.float64))
    got = radiance_at(inc, pbrfit.Material.metallic_workflow(p[:3], p[3], p[4]))
    np.testing.assert_allclose(got, want, rtol=1e-5, atol=0)
