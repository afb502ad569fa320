"""Fit every image of data_synthetic/ in its own workflow and print the errors against truth.

    python experiments/synthetic_roundtrip.py [--quick]

Writes experiments/results/synthetic_roundtrip.json and prints one row per image, then the
worst error of each kind for EXR (noise-free) and 16-bit PNG (1% noise) input.
"""

import argparse
import json
import os
import sys
import time
from pathlib import Path

import numpy as np

REPO = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(REPO))

from pbrfit import Material, fit, load_scene, read_image  # noqa: E402
from pbrfit.synthetic import truth_files  # noqa: E402


def main():
    parser = argparse.ArgumentParser(description=__doc__)
    parser.add_argument("--quick", action="store_true", help="roughness 0.3 only")
    args = parser.parse_args()
    folder = REPO / "data_synthetic"
    scene = load_scene(folder / "scene.json")
    rows = []
    for path in truth_files(folder):
        truth = json.loads(open(path).read())
        material = Material.from_dict(truth["truth"])
        if args.quick and material.roughness != 0.3:
            continue
        for kind in ("exr", "png"):
            t = time.perf_counter()
            result = fit(read_image(folder / truth[kind]), scene, model=material.model)
            row = {"image": truth[kind], "model": material.model,
                   "f0_error": float(np.abs(np.subtract(result.f0, material.f0)).max()),
                   "albedo_error": float(np.abs(np.subtract(result.material.albedo, material.albedo)).max()),
                   "roughness_error": abs(result.material.roughness - material.roughness),
                   "converged": result.converged, "iterations": result.iterations,
                   "seconds": time.perf_counter() - t}
            rows.append(row)
            print(f"{row['image']:<24}{row['model']:<10}F0 {row['f0_error']:.2e}  albedo "
                  f"{row['albedo_error']:.2e}  roughness {row['roughness_error']:.2e}  "
                  f"{row['iterations']:>4} it  {row['seconds']:.2f} s", flush=True)
    for kind in ("exr", "png"):
        sel = [r for r in rows if r["image"].endswith(kind)]
        worst = {k: max(sel, key=lambda r: r[k]) for k in ("f0_error", "albedo_error", "roughness_error")}
        print(f"\n{kind}: " + ", ".join(f"max {k} {w[k]:.2e} ({w['image']})" for k, w in worst.items())
              + f"; median fit time {np.median([r['seconds'] for r in sel]):.2f} s"
              + f"; {sum(not r['converged'] for r in sel)} not converged")
    out = REPO / "experiments" / "results"
    os.makedirs(out, exist_ok=True)
    (out / "synthetic_roundtrip.json").write_text(json.dumps(rows, indent=1))


if __name__ == "__main__":
    main()
