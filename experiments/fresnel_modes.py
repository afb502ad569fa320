"""Which Fresnel curve should a metal be fitted with? The cross-renderer error of Schlick, F82
and the exact conductor on Mitsuba 3's measured metals.

    python experiments/fresnel_modes.py [--quick] [--out DIR]

Spheres of Mitsuba 3's ``roughconductor`` (RGB variant, its measured Au, Al, Cr, Cu, Ag) at
alpha 0.05, 0.2 and 0.5 (Au and Al at 0.2 with --quick), rendered by Mitsuba
(:func:`pbrfit.reference.mitsuba_render`) under four directional lights at 25, 70, 120 and 150
degrees from the view axis (64x64), are fitted with ``--fresnel schlick``, ``f82`` and
``conductor`` (specular workflow, smith-ggx, the silhouette's pixels with n.v < 0.3 left out,
where Mitsuba averages a pixel the edge crosses and pbrfit samples its centre). Reported per
fit: the worst F0 error against the F0 of Mitsuba's own eta and k, the relative alpha error,
the relative RMS residual, and for F82 the fitted reflectance at 82 degrees (tint x Schlick)
against the exact one of Mitsuba's eta and k.

Writes to experiments/results/fresnel_modes/: fresnel_modes.csv, fresnel_modes.json and
fresnel_modes.png (F0 error per metal and roughness, one bar per curve).
"""

import numpy as np
from _common import finish, parse_args, print_table, write_csv, write_json

from pbrfit import fit
from pbrfit.brdf import F82_COS, f0_from_conductor, fresnel_conductor, fresnel_schlick
from pbrfit.geometry import pixel_geometry
from pbrfit.reference import grazing_scene, mitsuba_render

MODES = ("schlick", "f82", "conductor")




def main():
    import mitsuba as mi

    mi.set_variant("scalar_rgb")
    args = parse_args("fresnel_modes", __doc__)
    metals = ("Au", "Al") if args.quick else ("Au", "Al", "Cr", "Cu", "Ag")
    alphas = (0.2,) if args.quick else (0.05, 0.2, 0.5)
    scene = grazing_scene(64)
    geom = pixel_geometry(scene)
    inner = geom.mask & (geom.normal[..., 2] > 0.3)
    rows = []
    for metal in metals:
        for alpha in alphas:
            bsdf = {"type": "roughconductor", "material": metal, "alpha": alpha, "distribution": "ggx"}
            image = mitsuba_render(bsdf, scene)
            params = mi.traverse(mi.load_dict(bsdf))
            eta, k = np.array(params["eta.value"]), np.array(params["k.value"])
            f0, f82 = np.asarray(f0_from_conductor(eta, k)), np.asarray(fresnel_conductor(F82_COS, eta, k))
            for mode in MODES:
                r = fit(image, scene, model="specular", geometry="smith-ggx", fresnel=mode, mask=inner)
                row = {"metal": metal, "alpha": alpha, "fresnel": mode,
                       "f0_error": float(np.abs(np.subtract(r.f0, f0)).max()),
                       "alpha_error": abs(r.alpha / alpha - 1.0),
                       "relative_rms": float(r.rms / np.sqrt(np.mean(np.square(image[inner])))),
                       "converged": r.converged}
                if mode == "f82":
                    fitted_82 = np.asarray(r.material.f82_tint) * np.asarray(fresnel_schlick(F82_COS,
                                                                                             np.asarray(r.f0)))
                    row["f82_error"] = float(np.abs(fitted_82 - f82).max())
                rows.append(row)
            print(f"  {metal} alpha {alpha}: " + ", ".join(f"{row['fresnel']} F0 err {row['f0_error']:.4f}"
                                                          for row in rows[-3:]), flush=True)
    print_table(rows, ["metal", "alpha", "fresnel", ("f0_error", "F0 err"), ("alpha_error", "alpha err"),
                       ("relative_rms", "rel. RMS"), ("f82_error", "F82 err"), "converged"],
                title="Mitsuba 3's measured conductors fitted with each Fresnel curve")
    summary = {}
    for mode in MODES:
        sel = [r for r in rows if r["fresnel"] == mode]
        summary[mode] = {"max_f0_error": max(r["f0_error"] for r in sel),
                         "median_f0_error": float(np.median([r["f0_error"] for r in sel])),
                         "max_alpha_error": max(r["alpha_error"] for r in sel),
                         "max_f0_error_alpha_ge_0.2": max((r["f0_error"] for r in sel if r["alpha"] >= 0.2),
                                                          default=None)}
    best = min(MODES, key=lambda m: summary[m]["median_f0_error"])
    print(f"\nConclusion: fit metals with --fresnel {best} (median F0 error "
          f"{summary[best]['median_f0_error']:.4f}; schlick {summary['schlick']['median_f0_error']:.4f}, "
          f"f82 {summary['f82']['median_f0_error']:.4f}, conductor {summary['conductor']['median_f0_error']:.4f})")

    import matplotlib.pyplot as plt
    cases = [(m, a) for m in metals for a in alphas]
    x = np.arange(len(cases))
    fig, ax = plt.subplots(figsize=(max(6, 0.55 * len(cases)), 3.6))
    for i, mode in enumerate(MODES):
        err = [next(r["f0_error"] for r in rows if (r["metal"], r["alpha"], r["fresnel"]) == (*c, mode)) for c in cases]
        ax.bar(x + (i - 1) * 0.27, err, 0.27, label=mode)
    ax.axhline(0.01, color="grey", lw=0.8, ls="--")
    ax.set_xticks(x, [f"{m}\n{a:g}" for m, a in cases], fontsize=8)
    ax.set_yscale("log")
    ax.set_ylabel("worst F0 error")
    ax.set_title("Mitsuba 3 conductors (metal, alpha), fitted with each Fresnel curve")
    ax.legend()
    fig.tight_layout()
    fig.savefig(args.out / "fresnel_modes.png", dpi=120)
    write_csv(args.out / "fresnel_modes.csv", rows)
    write_json(args.out / "fresnel_modes.json", {"rows": rows, "summary": summary, "best": best})
    finish(args, "fresnel_modes")


if __name__ == "__main__":
    main()
