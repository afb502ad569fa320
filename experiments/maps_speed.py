"""How long do per-pixel maps take, and do they grow as pixels x images?

    python experiments/maps_speed.py [--quick] [--out DIR]

The painted height field of pbrfit.maps.objects at 40x40, 74x74 and 146x146 pixels (1,296,
4,900 and 20,164 fitted pixels) under 24, 48 and 96 directional lights, 1% noise (40x40 and 24
lights with --quick). Each is fitted twice with ``fit_maps`` given the uniform fit (the second,
warm, run is timed: no compilation), and the uniform fit itself is timed in the same run as the
baseline. Reported: seconds, microseconds per pixel x image (flat when the cost is linear in
pixels x images), and the maps' time over the uniform fit's.

Writes to experiments/results/maps_speed/: maps_speed.csv, maps_speed.json.
"""

import time

import numpy as np
from _common import finish, parse_args, print_table, write_csv, write_json

from pbrfit.maps import fit_maps
from pbrfit.maps.objects import bumps, painted, simulate_object
from pbrfit.photos import fit_dataset


def main():
    args = parse_args("maps_speed", __doc__)
    sizes = (40,) if args.quick else (40, 74, 146)
    lights = (24,) if args.quick else (24, 48, 96)
    rows = []
    for size in sizes:
        for n in lights:
            data, _ = simulate_object(bumps(size), painted(size), n_lights=n, noise=0.01)
            fit_dataset(data, model="metallic", scale="none")                     # compiled
            t0 = time.perf_counter()
            uniform = fit_dataset(data, model="metallic", scale="none")
            t_uniform = time.perf_counter() - t0
            fit_maps(data, scale="none", uniform=uniform)                         # compiled
            t0 = time.perf_counter()
            maps = fit_maps(data, scale="none", uniform=uniform)
            seconds = time.perf_counter() - t0
            pixels = int(maps.mask.sum())
            rows.append({"size": size, "pixels": pixels, "images": n, "seconds": seconds,
                         "us_per_pixel_image": 1e6 * seconds / (pixels * n), "uniform_seconds": t_uniform,
                         "maps_over_uniform": seconds / t_uniform,
                         "median_residual": float(np.nanmedian(maps.residual))})
            print(f"{pixels} pixels x {n} images: {seconds:.2f} s", flush=True)
    print_table(rows, ["pixels", "images", "seconds", "us_per_pixel_image", "uniform_seconds", "maps_over_uniform"],
                "per-pixel maps, warm (this machine only: compare the ratios)")
    per = [r["us_per_pixel_image"] for r in rows]
    print(f"cost per pixel x image: {min(per):.2f} to {max(per):.2f} us (max/min {max(per) / min(per):.2f})")
    write_csv(args.out / "maps_speed.csv", rows)
    write_json(args.out / "maps_speed.json", {"rows": rows})
    finish(args, "maps_speed")


if __name__ == "__main__":
    main()
