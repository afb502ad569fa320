"""Which Fresnel curve should a metal be fitted with? The cross-renderer error of Schlick, F82
and the exact conductor on Mitsuba 3's measured metals.

    python experiments/fresnel_modes.py [--quick] [--out DIR]

Spheres of Mitsuba 3's ``roughconductor`` (RGB variant, its measured Au, Al, Cr, Cu, Ni (Palik)
and Ag) at alpha 0.05, 0.2 and 0.5 (Au and Cr at 0.2 with --quick), rendered by Mitsuba
(:func:`pbrfit.reference.mitsuba_render`, each pixel its square's average) under four
directional lights (64x64) in three set-ups: ``grazing``, at 25, 70, 120 and 150 degrees from
the view axis (half vectors to 75 degrees), ``to 90``, at 20, 45, 70 and 90 degrees (half
vectors to 45 degrees), and ``to 82``, :data:`pbrfit.reference.F82_LIGHTS` (20, 45, 70 and 164
degrees: half vectors at 10, 22.5, 35 and 82 degrees, where Hoffman's curve meets the metal's;
``--quick``: grazing and to 82). Each is fitted with ``--fresnel schlick``, ``f82`` and
``conductor`` (specular workflow, smith-ggx, ``supersample=4``, the silhouette's pixels with
n.v < 0.3 left out; n.v < 0.1 for ``to 82``, whose fourth light lights only n.v 0.1-0.28).
Reported per fit: the worst F0 error against the F0 of Mitsuba's own eta and k, the relative
alpha error, the relative RMS residual, and for F82 the fitted reflectance at 82 degrees (tint x
Schlick) against the exact one of Mitsuba's eta and k.

Writes to experiments/results/fresnel_modes/: fresnel_modes.csv, fresnel_modes.json and
fresnel_modes.png (F0 error per metal and roughness, one bar per curve, one panel per set-up).
"""

import numpy as np
from _common import finish, parse_args, print_table, write_csv, write_json

from pbrfit import fit
from pbrfit.brdf import F82_COS, f0_from_conductor, fresnel, fresnel_conductor
from pbrfit.geometry import pixel_geometry
from pbrfit.reference import F82_LIGHTS, grazing_scene, mitsuba_render

MODES = ("schlick", "f82", "conductor")
#: Each set-up's light angles from the view axis (degrees) and the n.v its fitted pixels exceed.
SETUPS = {"grazing": ((25, 70, 120, 150), 0.3), "to 90": ((20, 45, 70, 90), 0.3), "to 82": (F82_LIGHTS, 0.1)}


def main():
    import mitsuba as mi

    mi.set_variant("scalar_rgb")
    args = parse_args("fresnel_modes", __doc__)
    metals = ("Au", "Cr") if args.quick else ("Au", "Al", "Cr", "Cu", "Ni_palik", "Ag")
    alphas = (0.2,) if args.quick else (0.05, 0.2, 0.5)
    setups = ("grazing", "to 82") if args.quick else tuple(SETUPS)
    rows = []
    for setup in setups:
        thetas, n_dot_v = SETUPS[setup]
        scene = grazing_scene(64, thetas)
        geom = pixel_geometry(scene)
        inner = geom.mask & (geom.normal[..., 2] > n_dot_v)
        for metal in metals:
            for alpha in alphas:
                rows += _case(mi, scene, inner, setup, metal, alpha)
                print(f"  {setup}, {metal} alpha {alpha}: " + ", ".join(
                    f"{row['fresnel']} F0 err {row['f0_error']:.4f}" for row in rows[-3:]), flush=True)
    print_table(rows, ["setup", "metal", "alpha", "fresnel", ("f0_error", "F0 err"), ("alpha_error", "alpha err"),
                       ("relative_rms", "rel. RMS"), ("f82_error", "F82 err"), "converged"],
                title="Mitsuba 3's measured conductors fitted with each Fresnel curve")
    summary = {}
    for setup in setups:
        for mode in MODES:
            sel = [r for r in rows if r["fresnel"] == mode and r["setup"] == setup]
            summary[f"{setup}, {mode}"] = {"max_f0_error": max(r["f0_error"] for r in sel),
                                           "median_f0_error": float(np.median([r["f0_error"] for r in sel])),
                                           "max_alpha_error": max(r["alpha_error"] for r in sel),
                                           "max_f82_error": max((r.get("f82_error", 0.0) for r in sel), default=None)}
    for key, value in summary.items():
        print(f"  {key}: F0 error max {value['max_f0_error']:.4f}, median {value['median_f0_error']:.4f}; "
              f"alpha error max {100 * value['max_alpha_error']:.1f} %")
    best = min(MODES, key=lambda m: summary[f"grazing, {m}"]["median_f0_error"])
    print(f"\nConclusion: fit metals with --fresnel {best} (grazing lights, median F0 error "
          + ", ".join(f"{m} {summary[f'grazing, {m}']['median_f0_error']:.4f}" for m in MODES) + ")")
    f82 = {s: summary[f"{s}, f82"] for s in setups}
    print("F82 curve, worst F0 / F82 error: " + "; ".join(
        f"{s} {v['max_f0_error']:.4f} / {v['max_f82_error']:.4f}" for s, v in f82.items())
          + f" (lights {', '.join(map(str, F82_LIGHTS))} degrees: its half vectors where Hoffman's curve is exact)")

    import matplotlib.pyplot as plt
    cases = [(m, a) for m in metals for a in alphas]
    x = np.arange(len(cases))
    fig, axes = plt.subplots(len(setups), 1, figsize=(max(6, 0.55 * len(cases)), 3.2 * len(setups)), squeeze=False)
    for ax, setup in zip(axes[:, 0], setups):
        for i, mode in enumerate(MODES):
            err = [next(r["f0_error"] for r in rows if (r["setup"], r["metal"], r["alpha"], r["fresnel"])
                        == (setup, *c, mode)) for c in cases]
            ax.bar(x + (i - 1) * 0.27, err, 0.27, label=mode)
        ax.axhline(0.01, color="grey", lw=0.8, ls="--")
        ax.set_xticks(x, [f"{m.split('_')[0]}\n{a:g}" for m, a in cases], fontsize=8)
        ax.set_yscale("log")
        ax.set_ylabel("worst F0 error")
        ax.set_title(f"Mitsuba 3 conductors (metal, alpha), lights {setup}"
                     f" ({', '.join(map(str, SETUPS[setup][0]))} deg)", fontsize=9)
        ax.legend(fontsize=8)
    fig.tight_layout()
    fig.savefig(args.out / "fresnel_modes.png", dpi=120)
    write_csv(args.out / "fresnel_modes.csv", rows)
    write_json(args.out / "fresnel_modes.json", {"rows": rows, "summary": summary, "best": best})
    finish(args, "fresnel_modes")


def _case(mi, scene, inner, setup, metal, alpha):
    """The three fits of one Mitsuba render, as rows."""
    bsdf = {"type": "roughconductor", "material": metal, "alpha": alpha, "distribution": "ggx"}
    image = mitsuba_render(bsdf, scene, footprint="area")
    params = mi.traverse(mi.load_dict(bsdf))
    eta, k = np.array(params["eta.value"]), np.array(params["k.value"])
    f0, f82 = np.asarray(f0_from_conductor(eta, k)), np.asarray(fresnel_conductor(F82_COS, eta, k))
    rows = []
    for mode in MODES:
        r = fit(image, scene, model="specular", geometry="smith-ggx", fresnel=mode, mask=inner, supersample=4)
        row = {"setup": setup, "metal": metal, "alpha": alpha, "fresnel": mode,
               "f0_error": float(np.abs(np.subtract(r.f0, f0)).max()),
               "alpha_error": abs(r.alpha / alpha - 1.0),
               "relative_rms": float(r.rms / np.sqrt(np.mean(np.square(image[inner])))),
               "converged": r.converged}
        if mode == "f82":
            m = r.material
            fitted_82 = np.asarray(fresnel(F82_COS, np.asarray(m.f0), m.fresnel, m.fresnel_params()))
            row["f82_error"] = float(np.abs(fitted_82 - f82).max())
        rows.append(row)
    return rows


if __name__ == "__main__":
    main()
