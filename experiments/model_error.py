"""How wrong are the parameters when the fit's shadowing term is not the one that made the
image, and which geometry term should a user fit with?

    python experiments/model_error.py [--quick] [--out DIR]

Images rendered with geometry="smith-ggx" (exact Smith G1 of GGX, as a path tracer) are fitted
with "schlick-ggx" (the lecture's real-time term, k = (roughness + 1)^2 / 8), and the reverse;
the same-geometry fits are the control (they measure the solver, not the model). Roughness
0.05..1 for a few materials (gold, aluminium and a red plastic in the metallic workflow, diamond
in the specular one), noise-free, through EXR files, the default scene (128x128; 64x64 with
--quick). Besides the bias in roughness and F0, the relative RMS image error of the fitted
material rendered with the fit's geometry is compared with that of the *true* parameters
rendered with it: which parameters reproduce the look in that shader.

Writes to experiments/results/model_error/: model_error.csv, model_error.json and
model_error.png (bias against true roughness, image error).
"""

import itertools
import tempfile

import numpy as np
from _common import finish, parse_args, print_table, relative_rms, through_file, write_csv, write_json

from pbrfit import GEOMETRIES, Material, default_scene, fit
from pbrfit.shading import render


def materials(quick):
    mats = {"gold": lambda r: Material.from_table("gold", r),
            "red plastic": lambda r: Material.metallic_workflow((0.6, 0.3, 0.1), 0.0, r)}
    if not quick:
        mats["aluminium"] = lambda r: Material.from_table("aluminium", r)
        mats["diamond"] = lambda r: Material.from_table("diamond", r)
    return mats


def main():
    args = parse_args("model_error", __doc__)
    size = 64 if args.quick else 128
    roughnesses = (0.2, 0.5, 0.8) if args.quick else (0.05, 0.1, 0.15, 0.2, 0.3, 0.4, 0.5, 0.6, 0.7, 0.8, 0.9, 1.0)
    scene = default_scene(size)
    rows = []
    with tempfile.TemporaryDirectory() as tmp:
        for (name, make), r, (made, fitted) in itertools.product(materials(args.quick).items(), roughnesses,
                                                                  itertools.product(GEOMETRIES, GEOMETRIES)):
            truth = make(r)
            image = through_file(render(truth, scene, geometry=made), "exr", tmp)
            res = fit(image, scene, model=truth.model, geometry=fitted)
            df0 = np.subtract(res.f0, truth.f0)
            rows.append({
                "material": name, "model": truth.model, "roughness": r, "rendered": made, "fitted": fitted,
                "control": made == fitted, "fit_roughness": res.material.roughness,
                "roughness_bias": res.material.roughness - r,
                "f0_bias_r": df0[0], "f0_bias_g": df0[1], "f0_bias_b": df0[2], "f0_bias_mean": float(df0.mean()),
                "f0_bias_max": float(np.abs(df0).max()),
                "diffuse_bias_max": float(np.abs(np.subtract(res.material.diffuse, truth.diffuse)).max()),
                "metallic_bias": None if truth.model != "metallic" else res.material.metallic - truth.metallic,
                "image_rms_fit": relative_rms(render(res.material, scene, geometry=fitted), image.pixels),
                "image_rms_truth": relative_rms(render(truth, scene, geometry=fitted), image.pixels),
                "converged": res.converged})
    write_csv(args.out / "model_error.csv", rows)
    summary = summarise(rows)
    plot(rows, args.out)
    write_json(args.out / "model_error.json", {"size": size, "roughnesses": roughnesses, "rows": rows,
                                               "summary": summary, "figures": ["model_error.png"], "quick": args.quick})
    cross = [r for r in rows if not r["control"]]
    print_table(cross, ["material", "roughness", ("rendered", "rendered with"), ("fitted", "fitted with"),
                        ("roughness_bias", "rough. bias"), ("f0_bias_mean", "F0 bias (mean RGB)"),
                        ("f0_bias_max", "max |F0 bias|"), ("image_rms_fit", "img err fit"),
                        ("image_rms_truth", "img err truth")],
                "Model error: fit with the other shadowing term (image errors are relative RMS, in the fit's geometry)")
    print()
    for key, s in summary.items():
        print(f"{key}: max |roughness bias| {s['max_abs_roughness_bias']:.3g} (at r={s['worst_roughness']:g}, "
              f"{s['worst_material']}), at r >= 0.5 {s['max_abs_roughness_bias_r05']:.3g}; max |F0 bias| "
              f"{s['max_abs_f0_bias']:.3g}; median image error fit {s['median_image_rms_fit']:.2%} vs true "
              f"parameters {s['median_image_rms_truth']:.2%}")
    conclude(summary)
    finish(args, "model_error")


def summarise(rows):
    out = {}
    for made, fitted in itertools.product(GEOMETRIES, GEOMETRIES):
        sel = [r for r in rows if r["rendered"] == made and r["fitted"] == fitted]
        w = max(sel, key=lambda r: abs(r["roughness_bias"]))
        hi = [r for r in sel if r["roughness"] >= 0.5]
        out[f"{made} -> {fitted}"] = {
            "control": made == fitted,
            "max_abs_roughness_bias": abs(w["roughness_bias"]), "worst_roughness": w["roughness"],
            "worst_material": w["material"],
            "max_abs_roughness_bias_r05": max((abs(r["roughness_bias"]) for r in hi), default=float("nan")),
            "mean_roughness_bias_r05": float(np.mean([r["roughness_bias"] for r in hi])) if hi else float("nan"),
            "max_abs_f0_bias": max(r["f0_bias_max"] for r in sel),
            "max_abs_f0_bias_r05": max((r["f0_bias_max"] for r in hi), default=float("nan")),
            "median_image_rms_fit": float(np.median([r["image_rms_fit"] for r in sel])),
            "median_image_rms_truth": float(np.median([r["image_rms_truth"] for r in sel])),
            "fit_beats_truth": sum(r["image_rms_fit"] < r["image_rms_truth"] for r in sel), "cases": len(sel)}
    return out


def conclude(summary):
    a, b = GEOMETRIES  # schlick-ggx, smith-ggx
    phys, rt = summary[f"{b} -> {a}"], summary[f"{a} -> {b}"]
    ctrl = max(summary[f"{g} -> {g}"]["max_abs_roughness_bias"] for g in GEOMETRIES)
    print(f"\nConclusion (controls: same geometry, max |roughness bias| {ctrl:.1e}):")
    print(f"  * Measuring a physical material (photographs behave like exact Smith): fit with {b}. Fitting "
          f"them with {a} biases roughness by up to {phys['max_abs_roughness_bias']:.3f} and F0 by up to "
          f"{phys['max_abs_f0_bias']:.3f}.")
    print(f"  * Matching a real-time shader that uses {a} (learnopengl, UE4-style k = (r+1)^2/8): fit with {a}: "
          f"in that shader the fitted parameters reproduce the image with a median {phys['median_image_rms_fit']:.2%} "
          f"error, the true physical ones with {phys['median_image_rms_truth']:.2%} "
          f"(fit better in {phys['fit_beats_truth']}/{phys['cases']} cases).")
    print(f"  * The reverse ({a}-rendered images fitted with {b}) biases roughness by up to "
          f"{rt['max_abs_roughness_bias']:.3f}: parameters tuned in a real-time shader are not physical values.")


def plot(rows, out):
    import matplotlib.pyplot as plt
    names = list(dict.fromkeys(r["material"] for r in rows))
    fig, axes = plt.subplots(1, 3, figsize=(16, 4.6), constrained_layout=True)
    styles = {(GEOMETRIES[1], GEOMETRIES[0]): "-", (GEOMETRIES[0], GEOMETRIES[1]): "--"}
    for (i, name), ((made, fitted), ls) in itertools.product(enumerate(names), styles.items()):
        sel = sorted((r for r in rows if r["material"] == name and r["rendered"] == made and r["fitted"] == fitted),
                     key=lambda r: r["roughness"])
        x = [r["roughness"] for r in sel]
        label = f"{name}: {made} image, {fitted} fit"
        axes[0].plot(x, [r["roughness_bias"] for r in sel], ls, color=f"C{i}", marker="o", ms=3, label=label)
        axes[1].plot(x, [r["f0_bias_mean"] for r in sel], ls, color=f"C{i}", marker="o", ms=3)
        axes[2].plot(x, [r["image_rms_fit"] for r in sel], ls, color=f"C{i}", marker="o", ms=3)
        axes[2].plot(x, [r["image_rms_truth"] for r in sel], ls, color=f"C{i}", marker="x", ms=4, alpha=0.45)
    ctrl = [r for r in rows if r["control"]]
    for ax, key in zip(axes[:2], ("roughness_bias", "f0_bias_mean")):
        ax.plot([r["roughness"] for r in ctrl], [r[key] for r in ctrl], "k.", ms=3, label="controls (same geometry)")
        ax.axhline(0, color="k", lw=0.6)
        ax.set_xlabel("true roughness")
    axes[0].set_ylabel("fitted - true roughness")
    axes[0].set_title("roughness bias")
    axes[1].set_ylabel("fitted - true F0 (mean over RGB)")
    axes[1].set_title("F0 bias")
    axes[2].set_yscale("log")
    axes[2].set_xlabel("true roughness")
    axes[2].set_ylabel("relative RMS image error, in the fit's geometry")
    axes[2].set_title("o: fitted parameters,  x: true parameters", fontsize=9)
    axes[0].legend(fontsize=7)
    fig.suptitle("Model error: images rendered with one shadowing-masking term, fitted with the other", fontsize=10)
    fig.savefig(out / "model_error.png", dpi=110)
    plt.close(fig)


if __name__ == "__main__":
    main()
