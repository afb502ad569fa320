"""How accurately does a fit recover F0 and roughness, per material, roughness, noise and file
format, in each workflow, and where does it fail worst?

    python experiments/recovery.py [--quick] [--out DIR]

The lecture's ten materials (pbrfit.F0_TABLE, Material.from_table) x roughness 0.05..1 x
relative Gaussian noise 0, 1%, 5% (as pbrfit.synthetic) x input file (8-bit PNG, 16-bit PNG,
EXR, written and read back by pbrfit), each fitted in both workflows ("metallic" and
"specular"). The default scene (three point lights)
at 64x64; each image is exposed so that its brightest pixel sits at 80% of white (the exposure
is known to the fit). A material's own
workflow is "native" (metals: metallic, dielectrics: specular); fitting a dielectric whose F0 is
not 0.04 in the metallic workflow cannot be exact, and shows how far off it lands.

Writes to experiments/results/recovery/: recovery.csv (one row per fit), recovery.json
(summary per model and condition, worst cases), heatmaps f0_MODEL.png and roughness_MODEL.png
(material x roughness, one panel per noise x format).
"""

import itertools
import tempfile
import time

import numpy as np
from _common import exposed_for, finish, noisy, parse_args, print_table, through_file, write_csv, write_json

from pbrfit import F0_TABLE, MODELS, Material, default_scene, fit
from pbrfit.shading import render

SIZE = 64


def grid(quick):
    if quick:
        return (("gold", "plastic_high"), (0.2, 0.6), (("exr", 0.0), ("png8", 0.01)))
    return (tuple(F0_TABLE), (0.05, 0.15, 0.3, 0.6, 1.0),
            tuple(itertools.product(("png8", "png16", "exr"), (0.0, 0.01, 0.05))))


def run_fits(materials, roughnesses, conditions):
    scene0 = default_scene(SIZE)
    rows, start = [], time.perf_counter()
    with tempfile.TemporaryDirectory() as tmp:
        for (i, name), (j, r), (k, (fmt, sigma)) in itertools.product(
                enumerate(materials), enumerate(roughnesses), enumerate(conditions)):
            truth = Material.from_table(name, r)
            scene = exposed_for(scene0, truth)
            seed = 10_000 + 1000 * i + 10 * j + k
            image = through_file(noisy(render(truth, scene), sigma, seed), fmt, tmp)
            for model in MODELS:
                res = fit(image, scene, model=model)
                df0 = np.subtract(res.f0, truth.f0)
                rows.append({
                    "material": name, "roughness": r, "format": fmt, "noise": sigma, "seed": seed,
                    "model": model, "native": model == truth.model,
                    "f0_err_r": df0[0], "f0_err_g": df0[1], "f0_err_b": df0[2],
                    "f0_err": float(np.abs(df0).max()),
                    "roughness_err": res.material.roughness - r,
                    "diffuse_err": float(np.abs(np.subtract(res.material.diffuse, truth.diffuse)).max()),
                    "clipped": res.n_clipped, "converged": res.converged, "seconds": res.seconds})
            if j == len(roughnesses) - 1 and k == len(conditions) - 1:
                print(f"  {name}: done, {time.perf_counter() - start:.0f} s", flush=True)
    return rows


def heatmaps(rows, materials, roughnesses, conditions, out):
    import matplotlib.pyplot as plt
    from matplotlib.colors import LogNorm
    fmts = list(dict.fromkeys(f for f, _ in conditions))
    noises = list(dict.fromkeys(s for _, s in conditions))
    written = []
    for model, (key, label) in itertools.product(MODELS, (("f0_err", "max |F0 error| (over RGB)"),
                                                          ("roughness_err", "|roughness error|"))):
        size = (3.2 * len(fmts) + 1, 0.32 * len(materials) * len(noises) + 1.4)
        fig, axes = plt.subplots(len(noises), len(fmts), figsize=size,
                                 squeeze=False, constrained_layout=True)
        norm = LogNorm(1e-4, 1.0)
        for (a, sigma), (b, fmt) in itertools.product(enumerate(noises), enumerate(fmts)):
            ax = axes[a, b]
            sel = {(x["material"], x["roughness"]): abs(x[key]) for x in rows
                   if x["model"] == model and x["format"] == fmt and x["noise"] == sigma}
            if not sel:
                ax.axis("off")
                continue
            m = np.array([[sel.get((n, r), np.nan) for r in roughnesses] for n in materials])
            im = ax.imshow(np.clip(m, 1e-4, 1.0), norm=norm, cmap="magma_r", aspect="auto")
            for (y, x), v in np.ndenumerate(m):
                if np.isfinite(v):
                    text = "<1e-4" if v < 1e-4 else f"{v:.0e}" if v < 0.01 else f"{v:.2f}"
                    ax.text(x, y, text, ha="center", va="center", fontsize=5.5,
                            color="white" if v > 0.03 else "black")
            ax.set_xticks(range(len(roughnesses)), [f"{r:g}" for r in roughnesses], fontsize=7)
            ax.set_yticks(range(len(materials)), [n + ("" if Material.from_table(n, 0.5).model == model else " *")
                                                  for n in materials], fontsize=7)
            ax.set_title(f"{fmt}, noise {sigma:.0%}", fontsize=8)
            if a == len(noises) - 1:
                ax.set_xlabel("true roughness", fontsize=7)
        fig.colorbar(im, ax=axes, shrink=0.6, label=label)
        fig.suptitle(f"{label}, fitted in the {model} workflow (* = not the material's own workflow)", fontsize=9)
        path = out / f"{key.split('_')[0]}_{model}.png"
        fig.savefig(path, dpi=110)
        plt.close(fig)
        written.append(path.name)
    return written


def summarise(rows, conditions):
    summary = []
    for model, (fmt, sigma), native in itertools.product(MODELS, conditions, (True, False)):
        sel = [x for x in rows if x["model"] == model and x["format"] == fmt and x["noise"] == sigma
               and x["native"] == native]
        if sel:
            f0, ro = np.array([x["f0_err"] for x in sel]), np.abs([x["roughness_err"] for x in sel])
            summary.append({"model": model, "format": fmt, "noise": sigma, "materials": "native" if native else "other",
                            "n": len(sel), "f0_err_median": float(np.median(f0)), "f0_err_max": float(f0.max()),
                            "rough_err_median": float(np.median(ro)), "rough_err_max": float(ro.max()),
                            "not_converged": sum(not x["converged"] for x in sel)})
    return summary


def worst(rows, n=5):
    out = {}
    for model, key in itertools.product(MODELS, ("f0_err", "roughness_err")):
        for native in (True, False):
            sel = [x for x in rows if x["model"] == model and x["native"] == native]
            sel.sort(key=lambda x: -abs(x[key]))
            out[f"{model}/{'native' if native else 'other'}/{key}"] = [
                {k: x[k] for k in ("material", "roughness", "format", "noise", "f0_err", "roughness_err")}
                for x in sel[:n]]
    return out


def main():
    args = parse_args("recovery", __doc__)
    materials, roughnesses, conditions = grid(args.quick)
    rows = run_fits(materials, roughnesses, conditions)
    write_csv(args.out / "recovery.csv", rows)
    figures = heatmaps(rows, materials, roughnesses, conditions, args.out)
    summary, worst_cases = summarise(rows, conditions), worst(rows)
    write_json(args.out / "recovery.json", {
        "size": SIZE, "materials": materials, "roughnesses": roughnesses,
        "conditions": [{"format": f, "noise": s} for f, s in conditions], "fits": len(rows),
        "summary": summary, "worst": worst_cases, "figures": figures, "quick": args.quick})
    print_table(summary, ["model", "materials", "format", ("noise", "noise"), "n", ("f0_err_median", "F0 err med"),
                          ("f0_err_max", "F0 err max"), ("rough_err_median", "rough err med"),
                          ("rough_err_max", "rough err max"), ("not_converged", "not conv.")],
                "Recovery: |error| over materials x roughness (native = the material's own workflow)")
    print("\nWorst cases (native workflow):")
    for key, cases in worst_cases.items():
        if "/native/" in key:
            c = cases[0]
            print(f"  {key:<32} {c['material']} r={c['roughness']:g} {c['format']} noise {c['noise']:.0%}: "
                  f"F0 err {c['f0_err']:.3g}, roughness err {c['roughness_err']:+.3g}")
    finish(args, "recovery")


if __name__ == "__main__":
    main()
