"""The study scripts of experiments/, each run with --quick into a temporary folder: their
figures and numbers are written, and they say what a user would look at first.
(About 2.5 minutes on two cores; deselect with -m "not experiments".)"""

import json
import math
import subprocess
import sys
from pathlib import Path

import pytest

REPO = Path(__file__).resolve().parents[1]
PHOTOS = REPO.parent / "shared" / "data" / "photos" / "cse455_chrome_gray"

pytestmark = pytest.mark.experiments


def run_quick(name, out):
    proc = subprocess.run([sys.executable, str(REPO / "experiments" / f"{name}.py"), "--quick", "--out", str(out)],
                          capture_output=True, text=True, timeout=300, cwd=REPO)
    assert proc.returncode == 0, proc.stdout[-2000:] + proc.stderr[-4000:]
    return proc.stdout


def files(out, *names):
    for name in names:
        assert (out / name).stat().st_size > 200, name
    return json.loads((out / f"{out.name}.json").read_text())


def test_recovery(tmp_path):
    out = tmp_path / "recovery"
    stdout = run_quick("recovery", out)
    data = files(out, "recovery.csv", "recovery.json", "f0_metallic.png", "f0_specular.png",
                 "roughness_metallic.png", "roughness_specular.png")
    clean = [s for s in data["summary"] if s["format"] == "exr" and s["noise"] == 0 and s["materials"] == "native"]
    assert len(clean) == 2   # both workflows
    for s in clean:          # noise-free float input, the material's own workflow: recovered to float32
        assert s["f0_err_max"] < 1e-3 and s["rough_err_max"] < 1e-3, s      # fits' rounding (3e-5 on one machine)
    # the worst cases are named, in the JSON and on stdout
    worst = data["worst"]["metallic/native/f0_err"][0]
    assert worst["material"] in stdout and "Worst cases" in stdout


def test_identifiability(tmp_path):
    out = tmp_path / "identifiability"
    stdout = run_quick("identifiability", out)
    data = files(out, "landscape.png", "errorbars.png", "lights.png", "errorbars.csv", "lights.csv")
    ratio = data["errorbar_ratio"]
    assert all(math.isfinite(v) for v in ratio.values())
    # the error bars tell the truth with noise of one size everywhere, and with noise that grows
    # with the signal (the sandwich covariance; the Gauss-Newton one's ratio was about 4 there)
    assert 0.3 < ratio["additive"] < 3 and 0.3 < ratio["relative"] < 3, ratio
    # with relative noise the linearised (sandwich) spread still does, parameter by parameter
    for row in data["errorbars"]:
        if not row["at_bound"]:
            assert 0.3 < row["ratio_to_linearised"] < 3, row
    rec = data["recommendation"]["one image"]
    assert rec["lights"] > 1 and "Recommendation for light placement" in stdout
    assert all(r["worst_stderr"] > 0 and math.isfinite(r["d_optimal"]) for r in data["lights"])


@pytest.fixture(scope="module")
def model_error(tmp_path_factory):
    out = tmp_path_factory.mktemp("quick") / "model_error"
    stdout = run_quick("model_error", out)
    return files(out, "model_error.png", "model_error.csv"), stdout


def test_model_error_bias_is_reported(model_error):
    data, stdout = model_error
    s = data["summary"]
    for key in ("smith-ggx -> schlick-ggx", "schlick-ggx -> smith-ggx"):
        bias = s[key]["max_abs_roughness_bias_r05"]   # roughness >= 0.5
        assert bias > 1e-3, (key, bias)
        assert f"{key}: max |roughness bias| {s[key]['max_abs_roughness_bias']:.3g}" in stdout
    assert "Conclusion" in stdout


def test_model_error_controls_recover_the_truth(model_error):
    """Same geometry for render and fit, noise-free: any bias is the solver's, not the model's,
    and would make the study's biases meaningless."""
    data, _ = model_error
    for r in data["rows"]:
        if r["control"]:
            assert abs(r["roughness_bias"]) < 1e-3 and r["f0_bias_max"] < 1e-2, r


@pytest.mark.skipif(not PHOTOS.is_dir(), reason="reference photographs ../shared/data/photos are not present")
def test_photographs(tmp_path):
    out = tmp_path / "photographs"
    stdout = run_quick("photographs", out)
    data = files(out, "fit.png", "holdout.png", "photographs.csv")
    best = data["best"]
    assert best is not None and not data["failures"]
    assert best["heldout_rms_mean"] < best["lambertian_rms_mean"], best   # the model beats Lambert on unseen images
    assert "held-out" in stdout


def test_cost(tmp_path):
    out = tmp_path / "cost"
    stdout = run_quick("cost", out)
    data = files(out, "cost.png", "cost.csv")
    by_size = sorted((r for r in data["rows"] if r["lights"] == 3), key=lambda r: r["size"])
    assert [r["size"] for r in by_size] == [64, 128, 256]
    # the linear model is stated with its figure (the times themselves are the machine's: no
    # test of them, as of any speed)
    assert math.isfinite(data["ns_per_pixel_light_step"]) and "ns per pixel x light x step" in stdout
    assert all(r["f0_error"] < 1e-2 for r in data["rows"])


def test_solver_choices(tmp_path):
    out = tmp_path / "solver_choices"
    run_quick("solver_choices", out)
    data = files(out)
    choices = {r["choice"] for r in data["rows"]}
    assert len(choices) == 5 and "normal equations (pbrfit)" in choices
    # every choice is compared at equal accuracy: each converges to the truth of its material
    for r in data["rows"]:
        assert r["converged"] and r["f0_error"] < 1e-4 and r["roughness_error"] < 1e-4, r
        assert r["time_over_pbrfit"] > 0


def test_inverse_rendering(tmp_path):
    """A material and three light positions, jointly, through the differentiable render: LM
    through pbrfit.fitting.image_residuals recovers both to 1e-3 from noise-free renders."""
    out = tmp_path / "inverse_rendering"
    stdout = run_quick("inverse_rendering", out)
    data = files(out, "inverse_rendering.png", "inverse_rendering.csv")
    lm, adam = data["rows"]
    assert lm["light_error"] < 1e-3 and lm["material_error"] < 1e-3, lm
    assert math.isfinite(adam["light_error"]) and adam["seconds"] > 0
    assert "Conclusion: Levenberg-Marquardt reaches" in stdout


def test_fresnel_modes(tmp_path):
    """Mitsuba 3's measured metals fitted with each Fresnel curve: the exact conductor's F0 is
    within 0.01 and better than Schlick's in both set-ups, the F82 curve's within 0.01 (and its
    82-degree reflectance within 0.03) under the lights made for it, and the study says which
    curve to fit."""
    out = tmp_path / "fresnel_modes"
    stdout = run_quick("fresnel_modes", out)
    data = files(out, "fresnel_modes.png", "fresnel_modes.csv")
    s = data["summary"]
    for setup in ("grazing", "to 82"):
        c = s[f"{setup}, conductor"]
        assert c["max_f0_error"] < 0.01 and c["max_alpha_error"] < 0.03, s
        assert c["median_f0_error"] < s[f"{setup}, schlick"]["median_f0_error"]
    assert s["to 82, f82"]["max_f0_error"] < 0.01 and s["to 82, f82"]["max_f82_error"] < 0.03, s
    assert f"Conclusion: fit metals with --fresnel {data['best']}" in stdout


def test_maps_fill(tmp_path):
    """Pixels without a highlight: the spatial fill gives their roughness closer than their own
    solutions and than the uniform fit's value, in each case of the study."""
    out = tmp_path / "maps_fill"
    stdout = run_quick("maps_fill", out)
    data = files(out, "maps_fill.png", "maps_fill.csv")
    for case, best in data["best"].items():
        rows = {r["fill"]: r for r in data["rows"] if r["case"] == case}
        assert best == "spatial", rows
        assert rows["spatial"]["unsure_roughness_error"] < 0.8 * rows["none"]["unsure_roughness_error"], rows
    assert "Best fill for the unsure pixels' roughness" in stdout
