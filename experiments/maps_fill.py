"""Pixels whose images hold no highlight: how should the maps fill in their roughness?

    python experiments/maps_fill.py [--quick] [--out DIR]

Objects of pbrfit.maps.objects (a height field of bumps, 64x64; 32x32 with --quick) rendered
under directional lights with 1% noise, fitted with ``fit_maps`` and each ``fill``:
``spatial`` (the confidence-weighted mean of the sure pixels around, the default), ``uniform``
(the uniform fit's value) and ``none`` (each pixel's own solution), without the Occam stage
(``occam=False``: the pixels the uniform material explains would take it, whatever the fill). Three cases:

* ``painted, 48 lights``: the issue's object (gold letters on red plastic on white paint, the
  paint's roughness 0.3 to 0.7 left to right);
* ``glossy painted, 24 lights``: the same with every roughness halved, under fewer lights:
  many pixels see no highlight;
* ``glossy gradient, 24 lights``: white paint alone, roughness 0.1 to 0.4 left to right (no
  edges between materials: what a spatial fill assumes).

Reported per case and fill: the pixels the fill took the roughness of (``unsure``: standard
error above pbrfit.maps.fit.SURE), the median roughness and albedo errors on them and on the
others, and the share of pixels within 3 standard errors of the truth (roughness).

Writes to experiments/results/maps_fill/: maps_fill.csv, maps_fill.json and maps_fill.png
(truth, each fill's roughness and the roughness standard error, for the glossy painted case).
"""

import numpy as np
from _common import finish, parse_args, print_table, write_csv, write_json

from pbrfit.maps import fit_maps
from pbrfit.maps.fit import FILLS
from pbrfit.maps.objects import WHITE_PAINT, bumps, painted, simulate_object


def _cases(size):
    glossy = painted(size)
    glossy[..., 4] *= 0.5
    gradient = np.empty((size, size, 5))
    gradient[:] = WHITE_PAINT
    gradient[..., 4] = 0.1 + 0.3 * np.arange(size)[None, :] / size
    return {"painted, 48 lights": (painted(size), 48), "glossy painted, 24 lights": (glossy, 24),
            "glossy gradient, 24 lights": (gradient, 24)}


def main():
    args = parse_args("maps_fill", __doc__)
    size = 32 if args.quick else 64
    normals = bumps(size)
    rows, shown = [], {}
    for case, (truth, n_lights) in _cases(size).items():
        data, _ = simulate_object(normals, truth, n_lights=n_lights, noise=0.01, seed=1)
        uniform_fit = None
        fitted = {}
        for fill in FILLS:
            maps = fit_maps(data, scale="none", fill=fill, uniform=uniform_fit, occam=False)
            uniform_fit = maps.uniform
            fitted[fill] = maps
        unsure = fitted["spatial"].filled[..., 4]
        sure = fitted["spatial"].mask & ~unsure
        for fill, maps in fitted.items():
            err = np.abs(maps.values - truth)
            row = {"case": case, "fill": fill, "pixels": int(maps.mask.sum()), "unsure": int(unsure.sum()),
                   "unsure_roughness_error": float(np.median(err[unsure][:, 4])) if unsure.any() else 0.0,
                   "unsure_albedo_error": float(np.median(err[unsure][:, :3])) if unsure.any() else 0.0,
                   "sure_roughness_error": float(np.median(err[sure][:, 4])),
                   "sure_albedo_error": float(np.median(err[sure][:, :3])),
                   "within_3se": float(np.mean(err[maps.mask][:, 4] < 3 * maps.stderr[maps.mask][:, 4] + 1e-4)),
                   "seconds": maps.seconds}
            rows.append(row)
        if case.startswith("glossy painted"):
            shown = {"truth": truth[..., 4], **{f: m.values[..., 4] for f, m in fitted.items()},
                     "stderr": fitted["spatial"].stderr[..., 4]}
    print_table(rows, ["case", "fill", "unsure", "unsure_roughness_error", "unsure_albedo_error",
                       "sure_roughness_error", "within_3se", "seconds"],
                "roughness of pixels without a highlight: median errors by fill")
    best = {}
    for case in _cases(4):
        mine = [r for r in rows if r["case"] == case]
        best[case] = min(mine, key=lambda r: r["unsure_roughness_error"])["fill"]
    print("Best fill for the unsure pixels' roughness: " + "; ".join(f"{c}: {f}" for c, f in best.items()))
    write_csv(args.out / "maps_fill.csv", rows)
    write_json(args.out / "maps_fill.json", {"rows": rows, "best": best, "size": size})
    _figure(args.out / "maps_fill.png", shown)
    finish(args, "maps_fill")


def _figure(path, shown):
    import matplotlib.pyplot as plt

    fig, axes = plt.subplots(1, len(shown), figsize=(2.6 * len(shown), 2.8), constrained_layout=True)
    for ax, (name, img) in zip(axes, shown.items()):
        im = ax.imshow(img, vmin=0, vmax=0.3 if name == "stderr" else 0.5, cmap="magma")
        ax.set_title(f"roughness: {name}" if name != "stderr" else "roughness stderr", fontsize=8)
        ax.set_xticks([])
        ax.set_yticks([])
        fig.colorbar(im, ax=ax, shrink=0.7)
    fig.savefig(path, dpi=90)
    plt.close(fig)


if __name__ == "__main__":
    main()
