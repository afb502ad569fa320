"""Does the lecture's model explain real photographs better than a Lambertian sphere does, and
which choices (light directions, workflow, decoding of the 8-bit files) matter?

    python experiments/photographs.py [--quick] [--out DIR]

The CSE 455 grey sphere (12 photographs, one light each) from ../shared/data/photos/, fitted
jointly with pbrfit.photos.fit_dataset (unknown exposure, Huber loss, every pixel) on half of the
images and judged on every pixel of the other half (held-out relative RMS error) against the
Lambertian baseline and the best isotropic BRDF that fit_dataset computes on the same split.
Varied: the light directions (the set's lights.txt, or calibrated by pbrfit.calibrate from the
chrome-sphere photographs), the workflow (metallic, specular), the decoding of the TGA files
(linear, sRGB) and the held-out split (3 seeds; 1 with --quick). The full run also fits the
chrome sphere itself. Skips with a message when the photographs are absent.

Writes to experiments/results/photographs/: photographs.csv, photographs.json,
fit.png (photo, fit and residual of held-out and fitted images, best configuration) and
holdout.png (held-out error of each configuration beside the Lambertian baseline).
"""

import itertools
import json
import sys
import tempfile
import time
from pathlib import Path

import numpy as np
from _common import SHARED_DATA, finish, parse_args, print_table, write_csv, write_json

from pbrfit.calibrate import calibrate_lights
from pbrfit.errors import InputError
from pbrfit.photos import fit_dataset, load_dataset, read_directions
from pbrfit.plot import plot_dataset_fit

PHOTOS = SHARED_DATA / "photos" / "cse455_chrome_gray"


def dataset(tmp, sphere, directions, encoding):
    """A pbrfit dataset JSON for the 12 photographs of ``sphere``, in ``tmp`` beside links to
    the photographs (so that the images keep their short names)."""
    folder = Path(tmp) / sphere
    if not folder.exists():
        folder.mkdir()
        for src in (PHOTOS / sphere).glob("*.tga"):
            (folder / src.name).symlink_to(src)
    spec = {"images": [{"file": f"{sphere}.{i}.tga",
                        "lights": [{"type": "directional", "direction": d.tolist(), "irradiance": 1.0}]}
                       for i, d in enumerate(directions)],
            "mask": f"{sphere}.mask.tga", "encoding": encoding}
    path = folder / f"dataset_{len(list(folder.glob('*.json')))}.json"
    path.write_text(json.dumps(spec))
    return load_dataset(path)


def main():
    args = parse_args("photographs", __doc__)
    if not PHOTOS.is_dir():
        where = PHOTOS.relative_to(SHARED_DATA.parent.parent)
        msg = f"skipped: the reference photographs are not present (looked for {where})"
        print(f"photographs: {msg}")
        write_json(args.out / "photographs.json", {"skipped": True, "reason": msg})
        return 0
    measured = read_directions(str(PHOTOS / "lights.txt"))
    calibrated, _ = calibrate_lights(PHOTOS / "chrome")
    angles = np.degrees(np.arccos(np.clip(np.sum(measured * calibrated, 1), -1, 1)))
    print(f"calibrated light directions vs lights.txt: median {np.median(angles):.1f} deg, max {angles.max():.1f} deg")
    lights = {"calibrated": calibrated, "lights.txt": measured}
    if args.quick:
        grid = [("gray", "calibrated", "metallic", "linear", 0)]
        max_samples = 20000
    else:
        grid = list(itertools.product(["gray"], lights, ("metallic", "specular"), ("linear", "srgb"), (0, 1, 2)))
        grid += [("chrome", "calibrated", "metallic", "linear", 0)]
        max_samples = None          # every pixel, as the command's default
    rows, results = [], {}
    with tempfile.TemporaryDirectory() as tmp:
        datasets = {}
        for sphere, light, model, encoding, seed in grid:
            key = (sphere, light, encoding)
            if key not in datasets:
                datasets[key] = dataset(tmp, sphere, lights[light], encoding)
            row = {"sphere": sphere, "lights": light, "model": model, "encoding": encoding, "seed": seed}
            t = time.perf_counter()
            try:
                r = fit_dataset(datasets[key], model=model, holdout=0.5, seed=seed, max_samples=max_samples)
            except InputError as e:   # a fit the package refuses to report (see the JSON)
                rows.append({**row, "error": str(e), "seconds": time.perf_counter() - t})
                print(f"{sphere} {light} {model} {encoding} seed {seed}: FAILED: {e}", file=sys.stderr, flush=True)
                continue
            h, m = r.holdout, r.material
            results[sphere, light, model, encoding, seed] = r
            rows.append({**row, "heldout_rms": h["relative_rms"], "lambertian_rms": h["lambertian_relative_rms"],
                         "limit_rms": h["limit_relative_rms"],
                         "gain": h["lambertian_relative_rms"] / h["relative_rms"],
                         "fit_rms": float(np.mean([im["relative_rms"] for im in r.images if im["role"] == "fit"])),
                         "roughness": m.roughness, "metallic": m.metallic, "f0_g": m.f0[1], "diffuse_g": m.diffuse[1],
                         "exposure": r.exposure, "converged": r.converged, "warnings": len(r.warnings),
                         "test_images": " ".join(h["test_images"]), "seconds": time.perf_counter() - t})
            print(f"{sphere} {light} {model} {encoding} seed {seed}: held-out {h['relative_rms']:.4f} "
                  f"(Lambertian {h['lambertian_relative_rms']:.4f}), {rows[-1]['seconds']:.1f} s", flush=True)
        configs = summarise(rows)
        ok = [c for c in configs if c["sphere"] == "gray" and c["n_ok"]]
        best = min(ok, key=lambda c: c["heldout_rms_mean"]) if ok else None
        if best:
            k = ("gray", best["lights"], best["model"], best["encoding"])
            seed = min(s for (*kk, s) in results if tuple(kk) == k)
            plot_dataset_fit(args.out / "fit.png", datasets[k[0], k[1], k[3]], results[(*k, seed)], max_images=4,
                             force=True)
    write_csv(args.out / "photographs.csv", rows)
    plot_holdout(configs, args.out)
    write_json(args.out / "photographs.json", {
        "photos": str(PHOTOS.relative_to(SHARED_DATA.parent.parent)),
        "light_angle_deg_median": float(np.median(angles)),
        "light_angle_deg_max": float(angles.max()), "max_samples": max_samples, "fits": rows, "configs": configs,
        "best": best, "failures": [r for r in rows if "error" in r], "figures": ["fit.png", "holdout.png"],
        "quick": args.quick})
    print_table(configs, ["sphere", "lights", "model", "encoding", ("n_ok", "fits ok"), ("n_failed", "failed"),
                          ("heldout_rms_mean", "held-out rms"), ("lambertian_rms_mean", "Lambertian rms"),
                          ("limit_rms_mean", "best isotropic rms"),
                          ("gain_mean", "Lambert/fit"), ("roughness_mean", "roughness")],
                "Photographs: held-out relative RMS error (mean over splits) against the Lambertian baseline")
    if best:
        print(f"\nbest: {best['lights']} lights, {best['model']} workflow, {best['encoding']} decoding: held-out error "
              f"{best['heldout_rms_mean']:.4f} vs Lambertian {best['lambertian_rms_mean']:.4f} "
              f"(x{best['gain_mean']:.2f} better)")
    finish(args, "photographs")
    return 0


def summarise(rows):
    configs = []
    for key in dict.fromkeys((r["sphere"], r["lights"], r["model"], r["encoding"]) for r in rows):
        sel = [r for r in rows if (r["sphere"], r["lights"], r["model"], r["encoding"]) == key]
        good = [r for r in sel if "error" not in r]
        c = dict(zip(("sphere", "lights", "model", "encoding"), key), n_ok=len(good), n_failed=len(sel) - len(good))
        for k in ("heldout_rms", "lambertian_rms", "limit_rms", "gain", "roughness", "exposure"):
            c[f"{k}_mean"] = float(np.mean([r[k] for r in good])) if good else None
        c["heldout_rms_spread"] = float(np.ptp([r["heldout_rms"] for r in good])) if good else None
        configs.append(c)
    return configs


def plot_holdout(configs, out):
    import matplotlib.pyplot as plt
    ok = [c for c in configs if c["n_ok"]]
    fig, ax = plt.subplots(figsize=(max(6, 0.9 * len(ok) + 2), 4.2), constrained_layout=True)
    x = np.arange(len(ok))
    ax.bar(x - 0.27, [c["heldout_rms_mean"] for c in ok], 0.27, yerr=[c["heldout_rms_spread"] / 2 for c in ok],
           label="pbrfit (Cook-Torrance)", color="C0", capsize=3)
    ax.bar(x, [c["lambertian_rms_mean"] for c in ok], 0.27, label="Lambertian baseline", color="C7")
    ax.bar(x + 0.27, [c["limit_rms_mean"] for c in ok], 0.27, label="best isotropic BRDF", color="C2")
    ax.set_xticks(x, [f"{c['sphere']}\n{c['lights']}\n{c['model']}\n{c['encoding']}"
                      + (f"\n({c['n_failed']} failed)" if c["n_failed"] else "") for c in ok], fontsize=7)
    ax.set_ylabel("held-out relative RMS error")
    ax.set_title("Held-out photographs (half of the 12 per split; bars: mean, whiskers: half the range over splits)",
                 fontsize=9)
    ax.legend(fontsize=8)
    fig.savefig(out / "holdout.png", dpi=110)
    plt.close(fig)


if __name__ == "__main__":
    sys.exit(main())
