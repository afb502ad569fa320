"""How does the cost of a fit grow with the work? Time and iterations of ``pbrfit.fit``
against image size and the number of lights, beside the linear growth that
"cost = pixels x lights x steps" predicts.

    python experiments/cost.py [--quick] [--out DIR]

Gold at roughness 0.35, noise-free, metallic workflow; sizes 64..512 with the default three
lights, and 1..16 lights on a 35-degree cone at 128x128 (the machinery is
``experiments/benchmark.py``'s). Writes ``cost.png``, ``cost.csv`` and ``cost.json`` under
``experiments/results/cost/``.
"""

from __future__ import annotations

import argparse
import csv
import json
import sys
from pathlib import Path

HERE = Path(__file__).resolve().parent
sys.path.insert(0, str(HERE))

import benchmark  # noqa: E402


def main():
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--quick", action="store_true", help="sizes 64..256 and 1, 3, 8 lights")
    parser.add_argument("--out", default=str(HERE / "results" / "cost"))
    args = parser.parse_args()
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    sizes, lights = ((64, 128, 256), (1, 3, 8)) if args.quick else ((64, 128, 256, 512), (1, 2, 3, 4, 8, 16))
    print("pbrfit.fit, gold roughness 0.35: median time per fit")
    rows = benchmark.cost_model(sizes, lights)
    slope = benchmark.plot_cost(out / "cost.png", rows, "pbrfit.fit: time per fit against the work")
    # how far the measured points are from the linear model (ratio measured / predicted)
    for r in rows:
        r["model_s"] = slope * r["work"] * r["iterations"]
        r["measured_over_model"] = r["median_s"] / r["model_s"]
    with open(out / "cost.csv", "w", newline="") as f:
        w = csv.DictWriter(f, fieldnames=list(rows[0]))
        w.writeheader()
        w.writerows(rows)
    (out / "cost.json").write_text(json.dumps({"ns_per_pixel_light_step": slope * 1e9, "rows": rows}, indent=1))
    print(f"\nlinear model: {slope * 1e9:.1f} ns per pixel x light x step; measured / model from "
          f"{min(r['measured_over_model'] for r in rows):.2f} to {max(r['measured_over_model'] for r in rows):.2f}")
    print(f"wrote {out / 'cost.png'}, cost.csv, cost.json")


if __name__ == "__main__":
    main()
