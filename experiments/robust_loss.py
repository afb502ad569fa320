"""Which loss should a dataset fit use? Synthetic photographs with outliers, and the real grey sphere.

    python experiments/robust_loss.py [--quick]

A red plastic sphere (albedo 0.6, 0.3, 0.1; roughness 0.3) under 8 directional lights, 1% noise,
unknown exposure; a fraction of the sphere's pixels is replaced by outliers (bright specks of
dust or interreflection, 2-5x the true value). Each loss fits the same images; the errors in
roughness, albedo and exposure are printed. With the shared photographs present, the held-out
error on the real grey sphere is printed for each loss too. Writes
experiments/results/robust_loss.json.
"""

import argparse
import json
import os
import sys
import tempfile
from pathlib import Path

import numpy as np

REPO = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(REPO))
sys.path.insert(0, str(REPO / "tests"))

from test_dataset import EXPOSURE, PLASTIC, write_diligent  # noqa: E402

from pbrfit.photos import fit_dataset, load_dataset  # noqa: E402

LOSSES = ("linear", "huber", "cauchy")


def main():
    parser = argparse.ArgumentParser(description=__doc__)
    parser.add_argument("--quick", action="store_true", help="one outlier fraction")
    args = parser.parse_args()
    fractions = (0.02,) if args.quick else (0.0, 0.01, 0.03, 0.1)
    rows = []
    for frac in fractions:
        with tempfile.TemporaryDirectory() as tmp:
            folder = write_diligent(Path(tmp) / "d", PLASTIC, exposure=EXPOSURE)
            rng = np.random.default_rng(7)
            from pbrfit import read_image, write_image
            for name in sorted(p for p in os.listdir(folder) if p[0].isdigit()):
                img = read_image(folder / name, encoding="linear").pixels.copy()
                lit = np.argwhere(img.mean(-1) > 0)
                pick = lit[rng.random(len(lit)) < frac]
                img[pick[:, 0], pick[:, 1]] *= rng.uniform(2, 5, (len(pick), 1))
                write_image(folder / name, img, encoding="linear", force=True)
            dataset = load_dataset(folder)
            for loss in LOSSES:
                r = fit_dataset(dataset, loss=loss)
                row = {"outliers": frac, "loss": loss,
                       "roughness_error": abs(r.material.roughness - PLASTIC.roughness),
                       "albedo_error": float(np.abs(np.subtract(r.material.albedo, PLASTIC.albedo)).max()),
                       "exposure_error": abs(r.exposure / EXPOSURE - 1)}
                rows.append(row)
                print(f"outliers {frac:4.0%}  {loss:<7} roughness error {row['roughness_error']:.4f}  "
                      f"albedo error {row['albedo_error']:.4f}  exposure error {row['exposure_error']:.2%}",
                      flush=True)
    photos = REPO.parent / "shared" / "data" / "photos" / "cse455_chrome_gray"
    if photos.is_dir():
        from pbrfit.calibrate import calibrate_lights
        directions, _ = calibrate_lights(photos / "chrome")
        spec = {"images": [{"file": str(photos / "gray" / f"gray.{i}.tga"),
                            "lights": [{"type": "directional", "direction": d.tolist(), "irradiance": 1.0}]}
                           for i, d in enumerate(directions)],
                "mask": str(photos / "gray" / "gray.mask.tga"), "encoding": "linear"}
        with tempfile.TemporaryDirectory() as tmp:
            path = Path(tmp) / "gray.json"
            path.write_text(json.dumps(spec))
            dataset = load_dataset(path)
            for loss in LOSSES:
                r = fit_dataset(dataset, loss=loss, holdout=0.5)
                h = r.holdout
                rows.append({"photo": "grey sphere", "loss": loss, "heldout_relative_rms": h["relative_rms"],
                             "lambertian_relative_rms": h["lambertian_relative_rms"]})
                print(f"grey sphere  {loss:<7} held-out relative rms {h['relative_rms']:.4f} "
                      f"(Lambertian {h['lambertian_relative_rms']:.4f})", flush=True)
    out = REPO / "experiments" / "results"
    os.makedirs(out, exist_ok=True)
    (out / "robust_loss.json").write_text(json.dumps(rows, indent=1))


if __name__ == "__main__":
    main()
