"""The text pbrfit prints: a fit's summary, the demo's truth-beside-fit table, a dataset's
per-image lines, and the plain-words warnings of :mod:`pbrfit.fitting.uncertainty`.

Text only: every number comes from a :class:`~pbrfit.result.FitResult`.
"""

from __future__ import annotations

import numpy as np

__all__ = ["LABELS", "NA_LEGEND", "dataset_lines", "demo_table", "fit_summary", "holdout_lines", "noise_line",
           "warning_text"]

#: How a parameter (or camera unknown) is named in a message.
LABELS = {"albedo_r": "albedo (red)", "albedo_g": "albedo (green)", "albedo_b": "albedo (blue)",
          "f0_r": "F0 (red)", "f0_g": "F0 (green)", "f0_b": "F0 (blue)",
          "diffuse_r": "diffuse (red)", "diffuse_g": "diffuse (green)", "diffuse_b": "diffuse (blue)",
          "f82_tint_r": "F82 tint (red)", "f82_tint_g": "F82 tint (green)", "f82_tint_b": "F82 tint (blue)",
          "edge_tint_r": "edge tint (red)", "edge_tint_g": "edge tint (green)", "edge_tint_b": "edge tint (blue)",
          "log_exposure": "exposure", "log_scale_r": "red scale", "log_scale_g": "green scale",
          "log_scale_b": "blue scale"}


def label(name: str) -> str:
    return LABELS.get(name, name)


def warning_text(code: str, **details) -> str:
    """The sentence of a warning ``code`` of :func:`pbrfit.fitting.uncertainty.standard_errors`."""
    if code == "unconstrained":
        return f"{label(details['name'])} is not constrained by the images: no pixel responds to it"
    if code == "singular":
        return ("the parameters are not identifiable together from these images "
                "(the normal equations are singular); fix some of them or add lights")
    if code == "trade-off":
        pairs = details["pairs"]
        shown = ", ".join(f"{pair} ({c:+.3f})" for pair, c in pairs[:3])
        more = f" and {len(pairs) - 3} more pairs" if len(pairs) > 3 else ""
        # a camera scale among them: knowing it is the fix; else one of the material's, or more lights
        camera = any(word in str(pair) for pair, _ in pairs for word in ("exposure", " scale"))
        fix = ("fix one of them (e.g. a known exposure: --scale none, where the lights' intensities are known)"
               if camera else "fix one of them")
        return (f"parameters trade off against each other: {shown}{more}; the images can hardly "
                f"tell them apart: {fix} or add lights")
    if code == "short-of-optimum":
        return (f"the fit's own Gauss-Newton model puts its optimum about {details['distance']:.0f} standard errors "
                "away, and solving again from there found no lower cost: the standard errors describe this "
                "point, and a better optimum may lie in that direction (a local minimum, or parameters that "
                "trade)")
    if code == "clipped":
        return (f"{100 * details['share']:.0f} % of the sphere's pixels ({details['clipped']}) have a clipped "
                "channel, the brightest among them: only their unclipped channels are fitted, and where every "
                "channel clipped the fit sees nothing, so that another material may explain the rest as well; take "
                "the images with less exposure (or merge brackets)")
    if code == "tinted-dielectric":
        shown = ", ".join(f"{v:.3f}" for v in details["f0"])
        return (f"F0 ({shown}) is a dielectric's, and tinted, as no dielectric's is: a camera's white balance, or "
                "lights of colours the scene does not give, tint the images so; fit it as a dielectric with a white "
                "balance (--model metallic --hold metallic=0 --scale white-balance), or give the lights' colours")
    if code == "smoothest":
        return (f"roughness is held at its lower bound {details['roughness']:.4f} (alpha "
                f"{details['roughness'] ** 2:.4f}): the highlight is sharper than the fit reaches, and the surface "
                "may be smoother still")
    if code == "rough-roughness":
        return (f"roughness is poorly constrained (± {details['stderr']:.2f}): the images show no clear "
                "highlight")
    raise ValueError(f"no text for warning {code!r}")


def _pm(value, err, held=False) -> str:
    if held:
        return f"{value:.4f} (held)"
    return f"{value:.4f} ± " + ("n/a" if err is None else f"{err:.4f}")


#: What a "± n/a" means (:func:`pbrfit.fitting.uncertainty.standard_errors` gives no standard
#: error there), printed below the values wherever one is shown.
NA_LEGEND = ("  ± n/a: no standard error: the images do not constrain that value (no pixel responds to it, or "
             "the parameters are not identifiable together), or it is held on a bound of its range, where the "
             "cost's curvature says nothing of how far it may move")

#: The width of a summary line's label ("white bal." and the values after it).
_LABEL = 12


def fit_summary(result) -> str:
    """A readable report: each parameter with its standard error."""
    m, se = result.material, result.stderr
    held = result.held or {}

    def rgb(name, values, key=None):
        errs = se.get(key or name) or [None] * 3
        return f"  {name:<{_LABEL}}" + "  ".join(_pm(v, e, f"{key or name}{c}" in held)
                                                for v, e, c in zip(values, errs, ("_r", "_g", "_b")))

    fresnel = "" if m.fresnel == "schlick" else f", fresnel {m.fresnel}"
    lines = [f"model {m.model}, geometry {result.geometry}{fresnel}, loss {result.loss}, "
             f"{result.n_pixels} pixels fitted ({result.n_clipped} clipped: their clipped channels left out)"]
    if m.model == "metallic":
        lines += [rgb("albedo", m.albedo),
                  f"  {'metallic':<{_LABEL}}{_pm(m.metallic, se['metallic'], 'metallic' in held)}"]
    else:
        lines.append(rgb("diffuse", m.albedo))
    if m.fresnel == "f82":
        lines.append(rgb("f82 tint", m.f82_tint, "f82_tint"))
    if m.fresnel == "conductor":
        from .brdf import edge_tint_from_conductor
        tint = np.asarray(edge_tint_from_conductor(np.array(m.eta), np.array(m.k))[1])
        lines += [rgb("edge tint", tint, "edge_tint"), f"  {'eta, k':<{_LABEL}}" + "  ".join(
            f"{e:.4f} + {k:.4f}i" for e, k in zip(m.eta, m.k)) + "   (the complex index per channel)"]
    lines += [f"  {'roughness':<{_LABEL}}{_pm(m.roughness, se['roughness'], 'roughness' in held)}"
              f"   (alpha = roughness^2 = {m.alpha:.4f})",
              rgb("f0", m.f0),
              f"  {'f0 (sRGB)':<{_LABEL}}" + "  ".join(f"{v:.4f}" for v in result.f0_srgb)]
    if result.exposure is not None:
        lines.append(f"  {'exposure':<{_LABEL}}{_pm(result.exposure, se.get('exposure'))}"
                     f"   ({np.log2(result.exposure):+.2f} stops)")
    if result.white_balance is not None:
        lines.append(rgb("white bal.", result.white_balance, "white_balance"))
    if any("± n/a" in line for line in lines):
        lines.append(NA_LEGEND)
    lines.append(f"  rms residual {result.rms:.3g}, {result.iterations} iterations, {result.seconds:.2f} s")
    if result.noise_ratio is not None:
        lines.append(noise_line(result.noise_ratio))
    if result.samples is not None:
        lines.append(f"  {result.samples} samples fitted over the training images (every usable pixel unless "
                     "--max-samples)")
    if result.model_choice is not None:
        lines.append(f"  model {result.model_choice['chosen']} chosen: {result.model_choice['why']}")
    if result.sphere_px is not None:
        x, y, r = result.sphere_px
        lines.append(f"  sphere refined by the images: centre ({x:.2f}, {y:.2f}) px, radius {r:.2f} px")
    if result.left_out:
        lines.append("  left out: " + ", ".join(f"{name} ({why})" for name, why in result.left_out.items()))
    if result.scale_from is not None:
        lines.append(f"  camera scale from the {result.scale_from} (the specular workflow cannot tell it from "
                     "its colours)")
    if result.holdout is not None:
        lines.append(holdout_lines(result.holdout))
    if result.on_bounds:
        shown = ", ".join(f"{label(k)} ({v})" for k, v in result.on_bounds.items())
        lines.append(f"  on their bounds: {shown}; the active set holds them there, as the images pull them "
                     "past the bound")
    if result.correlations:
        lines.append("  correlations " + ", ".join(f"{k} {v:+.2f}" for k, v in result.correlations.items()))
    lines.append("  converged" if result.converged else f"  NOT CONVERGED: {result.message}")
    if result.poor_fit:
        lines.append(f"  POOR FIT: {result.poor_fit}")
        lines.append("  (the ± above are those of a model that explains its images: this one does not, so its errors "
                     "are larger)")
    lines += [f"  warning: {w}" for w in result.warnings]
    return "\n".join(lines)


def noise_line(ratio: float) -> str:
    """The line of a fit's residual against its images' own noise (``FitResult.noise_ratio``)."""
    from .fitting.diagnosis import MODEL_ERROR_FACTOR
    line = f"  the residual is {ratio:.2f} times the images' own noise"
    if ratio <= MODEL_ERROR_FACTOR:
        return line + " (the model explains all but the noise)"
    return (line + ": the model misses something the images hold (vignetting, a black level or tone curve, "
            "errors in the lights, interreflections, or a material it cannot reproduce), which the standard errors "
            "(of the noise alone) do not count: the values may be off by more than they say")


def holdout_lines(h) -> str:
    """The held-out figures, and how to read them (with refined lights, which they are), and the
    images' own noise beside them."""
    from .fitting.diagnosis import MODEL_ERROR_FACTOR
    gap = h["relative_rms"] / h["limit_relative_rms"] if h.get("limit_relative_rms") else float("nan")
    given = h.get("given_lights_relative_rms")
    refined = "" if given is None else (f"   (each held-out image's light refined from its own pixels, the material "
                                        f"held; under the given lights {given:.4f})")
    return (f"  held-out relative rms on {len(h['test_images'])} images, {h.get('pixels', 0)} pixels:\n"
            f"    Lambertian sphere   {h['lambertian_relative_rms']:.4f}\n"
            f"    this fit            {h['relative_rms']:.4f}{refined}\n"
            f"    best isotropic BRDF {h['limit_relative_rms']:.4f}   (this fit / best = {gap:.2f}; above 1 is the "
            "model's error beyond what any isotropic BRDF of these normals misses)"
            + ("" if h.get("noise_ratio") is None else
               f"\n    this fit's error is {h['noise_ratio']:.2f} times the held-out images' own noise (1: a model "
               "without error; on all but their brightest tenth)"
               + ("" if h["noise_ratio"] <= MODEL_ERROR_FACTOR else ": the model misses something they hold")))


def dataset_lines(result) -> str:
    """One line per image of a dataset fit: its role, pixels, clipped pixels, relative RMS."""
    def light(im):
        if "light" not in im:
            return ""
        lt = im["light"]
        power, err = lt["power"], lt["stderr"]["power"]
        if isinstance(power, list):        # RGB (--scale white-balance)
            return (f"  light moved {lt['correction_deg']:.2f} ± {lt['stderr']['direction_deg']:.2f} deg, "
                    "power x(" + ", ".join(f"{p:.3f} ± {e:.2g}" for p, e in zip(power, err)) + ")")
        return (f"  light moved {lt['correction_deg']:.2f} ± {lt['stderr']['direction_deg']:.2f} deg, "
                f"power x{power:.3f} ± {err:.2g}")

    return "\n".join(f"    {im['file']:<28} {im['role']:<9} {im['pixels']:>6} px  {im['clipped']:>5} clipped  "
                     + ("relative rms —  (a black image)" if im["relative_rms"] is None else
                        f"relative rms {im['relative_rms']:.4f}") + light(im) for im in result.images)


def demo_table(truth, result) -> str:
    """The demo's table: the true material beside the fitted one with standard errors."""
    fitted, se = result.material, result.stderr
    rows = [("F0 (linear)", truth.f0, result.f0, se["f0"]),
            ("albedo", truth.albedo, fitted.albedo, se["albedo"]),
            ("metallic", [truth.metallic], [fitted.metallic], [se["metallic"]]),
            ("roughness", [truth.roughness], [fitted.roughness], [se["roughness"]])]
    lines = [f"\n  {'':<12}{'truth':<27}fit (± standard error)"]
    for name, t, f, e in rows:
        lines.append(f"  {name:<12}{'  '.join(f'{v:.4f}' for v in t):<27}"
                     + "  ".join(_pm(v, s) for v, s in zip(f, e)))
    if any("± n/a" in line for line in lines):
        lines.append(NA_LEGEND)
    lines.append(f"\n  rms residual {result.rms:.3g}, {result.iterations} iterations, {result.seconds:.1f} s"
                 + ("" if result.converged else f", NOT CONVERGED: {result.message}"))
    return "\n".join(lines)
