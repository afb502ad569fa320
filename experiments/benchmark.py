"""How fast is pbrfit? One fit against the SciPy fit a user would otherwise write, the cost
model, batches and the command line, all measured in one run on this machine.

    python experiments/benchmark.py [--quick] [--out DIR]

1. **One fit**: the default scene (256x256, three point lights), metallic workflow, gold at
   roughness 0.35, noise-free. Contenders:

   * ``pbrfit.fit``: the pipeline as users call it (profile start, Levenberg-Marquardt, the
     active set of bounds, standard errors);
   * ``pbrfit LM``: pbrfit's compiled Levenberg-Marquardt alone, from the common start
     (albedo 0.5, metallic 0.5, roughness 0.5), its tolerances rtol 1e-4 / atol 1e-5;
   * ``scipy trf``: the BASELINE below, ``scipy.optimize.least_squares(method="trf")`` on a
     NumPy version of the same model, finite-difference Jacobian, ftol = xtol = gtol = 1e-8,
     from the common start, and again from pbrfit's own start (so that the start is shared).

   Printed: median wall time after compilation (and two untimed calls) over repeated runs
   (pbrfit.fit and the baseline in turn: :func:`interleaved`), the first call's time
   (compilation included), iterations (function evaluations for SciPy), the worst error in F0
   and roughness, and baseline / contender.
2. **Cost model**: pbrfit.fit's time against image size (64..512) and the number of lights
   (1..16), with the straight line through the origin that "cost = pixels x lights x steps"
   predicts; and the residual kernel's flop rate (XLA's own flop count / measured time)
   against this machine's measured peak (a float32 matrix product).
3. **Batches**: ``pbrfit.fit_batch`` on N = 1024 images of 64x64 (256 with --quick), in a
   fresh process: total time, fits per second, peak resident memory.
   Then the first-order contender (:func:`contenders.adam_contender`: optax's Adam on the same
   residual, from the common start, a sweep of learning rates): the time until it is as
   accurate as pbrfit.fit (and 1e-3, 1e-4); and where one pbrfit.fit spends its time
   (:func:`contenders.fit_stages`).
3b. **A dense photograph set**: 96 images, every pixel of the sphere (~1.5 M samples), one
   directional light each: ``fit_dataset`` against SciPy's ``least_squares`` on the same
   samples, each in a fresh process (pbrfit before and after SciPy), with peak memory; and
   ``fit_dataset`` with its defaults, as ``pbrfit fit FOLDER`` runs it
   (:func:`contenders.dense_dataset`).
4. **The command line**: ``pbrfit fit IMAGE`` as a new process, with an empty cache folder
   (cold: the fit's programs traced, compiled and kept) and again with the folder it filled
   (warm: the kept executables loaded, nothing traced or compiled), seven times, each beside a
   bare ``python -c "import jax"`` (the medians' ratio, and each pair's); peak memory of each;
   and ``pbrfit --help``.
   Python's bytecode is written and kept, as for an installed package.

Writes ``benchmark.json`` and ``cost.png`` under ``experiments/results/benchmark/``.
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

REPO = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(REPO))



import jax  # noqa: E402
import jax.numpy as jnp  # noqa: E402

sys.path.insert(0, str(Path(__file__).resolve().parent))
import contenders  # noqa: E402

import pbrfit  # noqa: E402
import pbrfit.fitting as F  # noqa: E402
from pbrfit.geometry import incidence, light_arrays, pixel_geometry  # noqa: E402
from pbrfit.scene import Light, Scene  # noqa: E402
from pbrfit.shading import shading_terms  # noqa: E402

START = np.array([0.5, 0.5, 0.5, 0.5, 0.5])
#: Timed calls of a contender that takes milliseconds (after WARMUP untimed ones): a median
#: of many costs nothing next to SciPy's seconds.
FAST_REPEATS, WARMUP = 15, 2
TRUTH = pbrfit.Material.from_table("gold", 0.35)


# --- BASELINE: the lecture's model in plain NumPy, as a user would write it for SciPy ---------

def numpy_render(p, n_dot_v, n_dot_l, n_dot_h, h_dot_v, radiance):
    albedo, metallic, roughness = p[:3], p[3], p[4]
    f0 = 0.04 * (1 - metallic) + albedo * metallic
    alpha = max(roughness**2, 1e-3)
    a2 = alpha * alpha
    d = a2 / (np.pi * (n_dot_h**2 * (a2 - 1) + 1) ** 2)
    k = (roughness + 1) ** 2 / 8
    g = n_dot_v / (n_dot_v * (1 - k) + k) * n_dot_l / (n_dot_l * (1 - k) + k)
    f = f0 + (1 - f0) * (1 - h_dot_v[..., None]) ** 5
    spec = f * (d * g / np.maximum(4 * n_dot_v * n_dot_l, 1e-7))[..., None]
    diffuse = (1 - f) * albedo * (1 - metallic) / np.pi
    return np.sum((diffuse + spec) * radiance * n_dot_l[..., None], axis=-2)


def scipy_fit(target, inc, start):
    from scipy.optimize import least_squares

    cos = [np.asarray(x, np.float64) for x in (inc.n_dot_v, inc.n_dot_l, inc.n_dot_h, inc.h_dot_v)]
    radiance = np.asarray(inc.radiance, np.float64)
    lo, hi = np.array(F.PARAMETRISATIONS["metallic"].lo), np.array(F.PARAMETRISATIONS["metallic"].hi)
    sol = least_squares(lambda p: (numpy_render(p, *cos, radiance) - target).ravel(),
                        np.clip(start, lo + 1e-9, hi - 1e-9), bounds=(lo, hi), method="trf",
                        ftol=1e-8, xtol=1e-8, gtol=1e-8)
    return sol.x, sol.nfev


# --- helpers ----------------------------------------------------------------------------------

def timed(fn, repeats, warmup=0):
    """(first result, first call s, median s of ``repeats`` more calls after ``warmup`` untimed
    ones; with none, the first call's). A compiled fit's second and third calls are still
    slower than the rest (35-38 ms against 24-30 ms for one 256x256 fit here): a median of
    three calls right after the first measured them rather than the fit."""
    t = time.perf_counter()
    first = fn()
    first_s = time.perf_counter() - t
    for _ in range(warmup):
        fn()
    times = []
    for _ in range(repeats):
        t = time.perf_counter()
        fn()
        times.append(time.perf_counter() - t)
    return first, first_s, float(np.median(times)) if times else first_s


def interleaved(fast, slow, rounds, per_round):
    """Median seconds of ``fast`` (``per_round`` calls a round) and of ``slow`` (one call a
    round) over ``rounds`` rounds, taken in turn: this machine's speed drifts by a third over
    minutes, and two medians taken minutes apart measured the drift as much as the fits."""
    fast_s, slow_s = [], []
    for _ in range(rounds):
        for _ in range(per_round):
            t = time.perf_counter()
            fast()
            fast_s.append(time.perf_counter() - t)
        t = time.perf_counter()
        slow()
        slow_s.append(time.perf_counter() - t)
    return float(np.median(fast_s)), float(np.median(slow_s))


def errors(p, material=TRUTH):
    """(F0 error, roughness error) of metallic-workflow parameters ``p`` against ``material``."""
    f0 = 0.04 * (1 - p[3]) + np.asarray(p[:3]) * p[3]
    return float(np.abs(f0 - material.f0).max()), float(abs(p[4] - material.roughness))


def ring_scene(size: int, n_lights: int) -> Scene:
    """The default camera and sphere with ``n_lights`` point lights on a cone of 35 degrees
    around the view axis (the default scene itself for 3)."""
    base = pbrfit.default_scene(size)
    if n_lights == 3:
        return base
    angles = 2 * np.pi * np.arange(n_lights) / n_lights
    tilt = np.radians(35.0)
    lights = tuple(Light("point", position=(4 * np.sin(tilt) * np.cos(a), 4 * np.sin(tilt) * np.sin(a),
                                            4 * np.cos(tilt)), intensity=30.0 / n_lights) for a in angles)
    return Scene(base.camera, base.sphere, lights)


def samples(scene):
    geom = pixel_geometry(scene)
    idx = np.flatnonzero(geom.mask)
    inc = incidence(geom.normal.reshape(-1, 3)[idx], geom.position.reshape(-1, 3)[idx], light_arrays(scene))
    return idx, inc


def solver_inputs(target, inc):
    """(target, weight, terms) of one fit as pbrfit.fit hands them to its solver (a batch of
    one, in units of the image's mean)."""
    unit = float(target.mean())
    terms = shading_terms(inc)
    terms = terms.in_units(unit)
    return jax.tree_util.tree_map(lambda x: jnp.asarray(x)[None],
                                  (target.T / unit, np.ones(target.T.shape, np.float32), terms))


def profile_start(batch):
    """pbrfit's start (the roughness profile) of the :func:`solver_inputs` ``batch``."""
    n = batch[0].shape[-1]
    unit = jnp.ones(1, batch[0].dtype)         # the batch's terms are in the image's units already
    p, _ = F.start_batch(*batch, unit, jnp.asarray(F.coarse(n)), model="metallic", geometry="schlick-ggx")
    return np.asarray(p)[0]


# --- 1. one fit -------------------------------------------------------------------------------

def single_fit(repeats, adam_budget):
    scene = pbrfit.default_scene(256)
    image = pbrfit.render(TRUTH, scene)
    idx, inc = samples(scene)
    target = image.reshape(-1, 3)[idx]
    rows = []

    def ours():
        return pbrfit.fit(image, scene)

    def baseline():
        return scipy_fit(target, inc, START)
    res, first_s, _ = timed(ours, 0, WARMUP)
    (x, nfev), base_first_s, _ = timed(baseline, 0)
    rounds = max(2, repeats // 2)           # pbrfit.fit and the baseline measured in turn
    median_s, base_s = interleaved(ours, baseline, rounds, -(-FAST_REPEATS // rounds))
    p = np.array([*res.material.albedo, res.material.metallic, res.material.roughness])
    rows.append(dict(contender="pbrfit.fit", first_s=first_s, median_s=median_s, iterations=res.iterations,
                     converged=res.converged, **dict(zip(("f0_error", "roughness_error"), errors(p)))))

    # the solver alone from the common start, on the same samples and units as pbrfit.fit
    batch = solver_inputs(target, inc)

    def lm():   # the solver alone: Levenberg-Marquardt with the active set of bounds
        return F.solve_bounded(START[None].astype(np.float32), *batch, model="metallic", geometry="schlick-ggx",
                                scale="none", max_steps=256, rtol=np.float32(1e-4), atol=np.float32(1e-5))
    out, first_s, median_s = timed(lm, FAST_REPEATS, WARMUP)
    rows.append(dict(contender="pbrfit LM, common start", first_s=first_s, median_s=median_s,
                     iterations=int(out[3][0]), converged=int(out[2][0]) == 0,
                     **dict(zip(("f0_error", "roughness_error"), errors(out[0][0])))))

    rows.append(dict(contender="scipy trf, common start (BASELINE)", first_s=base_first_s, median_s=base_s,
                     iterations=int(nfev), converged=True, **dict(zip(("f0_error", "roughness_error"), errors(x)))))
    own_start = profile_start(batch)
    (x, nfev), first_s, median_s = timed(lambda: scipy_fit(target, inc, own_start), max(1, repeats // 2))
    rows.append(dict(contender="scipy trf, pbrfit's start", first_s=first_s, median_s=median_s, iterations=int(nfev),
                     converged=True, **dict(zip(("f0_error", "roughness_error"), errors(x)))))
    base = rows[2]["median_s"]
    for r in rows:
        r["baseline_over_this"] = base / r["median_s"]
    ours = max(rows[0]["f0_error"], rows[0]["roughness_error"])
    accuracies = sorted({1e-3, 1e-4, max(ours, 1e-7)}, reverse=True)
    adam = contenders.adam_contender(batch, errors, accuracies, budget_s=adam_budget)
    return dict(pixels=int(len(idx)), rows=rows, adam=adam, accuracies=accuracies,
                stages=contenders.fit_stages(image, scene, FAST_REPEATS))


# --- 2. cost model ----------------------------------------------------------------------------

def cost_model(sizes, lights):
    """pbrfit.fit's median time and iterations per (image size, light count)."""
    out = []
    for size, n_lights in [(s, 3) for s in sizes] + [(sizes[1], n) for n in lights if n != 3]:
        scene = ring_scene(size, n_lights)
        image = pbrfit.render(TRUTH, scene)
        res, first_s, median_s = timed(lambda: pbrfit.fit(image, scene), FAST_REPEATS, WARMUP)
        out.append(dict(size=size, lights=n_lights, pixels=res.n_pixels, work=res.n_pixels * n_lights,
                        iterations=res.iterations, first_s=first_s, median_s=median_s,
                        f0_error=float(np.abs(np.subtract(res.f0, TRUTH.f0)).max())))
        print(f"  {size:>4}x{size:<4} {n_lights:>2} lights  {res.n_pixels:>7} px  {res.iterations:>3} it  "
              f"{median_s * 1e3:8.1f} ms", flush=True)
    return out


def flop_rate(repeats=50):
    """The residual kernel's achieved rate (XLA's flop count of one evaluation over its median
    time) and this machine's peak as measured by a 2048x2048 float32 matrix product."""
    scene = pbrfit.default_scene(256)
    idx, inc = samples(scene)
    terms = shading_terms(inc)
    target = jnp.asarray(pbrfit.render(TRUTH, scene).reshape(-1, 3)[idx].T)
    args = (target, jnp.ones(len(idx), jnp.float32), terms)
    residual = jax.jit(lambda p, a: F.residuals(p, a, "metallic", "schlick-ggx"))
    p = jnp.asarray(START, jnp.float32)

    def rate(fn, *a):
        compiled = fn.lower(*a).compile()
        flops = compiled.cost_analysis()
        flops = (flops[0] if isinstance(flops, list) else flops)["flops"]
        jax.block_until_ready(compiled(*a))
        t = time.perf_counter()
        for _ in range(repeats):
            out = compiled(*a)
        jax.block_until_ready(out)
        dt = (time.perf_counter() - t) / repeats
        return flops, dt

    flops, dt = rate(residual, p, args)
    a = jnp.ones((2048, 2048), jnp.float32)
    mflops, mdt = rate(jax.jit(lambda x: x @ x), a)
    return dict(residual_flops=flops, residual_s=dt, residual_gflops=flops / dt / 1e9,
                peak_gflops=mflops / mdt / 1e9, fraction_of_peak=(flops / dt) / (mflops / mdt))


# --- 3. batches, 4. the command line (fresh processes) ----------------------------------------

_BATCH = """
import json, resource, sys, time
import numpy as np
import pbrfit
n = int(sys.argv[1])
scene = pbrfit.default_scene(64)
rng = np.random.default_rng(0)
mats = [pbrfit.Material.metallic_workflow(rng.uniform(0.05, 1, 3), float(rng.choice([0.0, 1.0])),
                                          rng.uniform(0.1, 1)) for _ in range(n)]
images = np.stack([pbrfit.render(m, scene) for m in mats])
t = time.perf_counter(); pbrfit.fit_batch(images[:16], scene); warm = time.perf_counter() - t
t = time.perf_counter(); out = pbrfit.fit_batch(images, scene); total = time.perf_counter() - t
err = max(max(np.abs(np.subtract(r.f0, m.f0)).max(), abs(r.material.roughness - m.roughness))
          for r, m in zip(out, mats))
print(json.dumps(dict(n=n, first_chunk_s=warm, total_s=total, fits_per_s=n / total,
                      converged=sum(r.converged for r in out), worst_error=float(err),
                      peak_rss_gib=resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 2**20)))
"""


def batched(n):
    env = dict(os.environ, PBRFIT_CACHE_DIR="off")
    proc = subprocess.run([sys.executable, "-c", _BATCH, str(n)], capture_output=True, text=True, env=env,
                          check=True)
    return json.loads(proc.stdout.strip().splitlines()[-1])


#: Warm command lines measured, each beside a bare ``import jax`` (medians of each reported).
WARM_RUNS = 7


def command_line():
    pbrfit_exe = str(Path(sys.executable).with_name("pbrfit"))
    cmd = [pbrfit_exe] if os.path.exists(pbrfit_exe) else [sys.executable, "-m", "pbrfit.cli"]
    out, memory = {}, {}
    with tempfile.TemporaryDirectory() as tmp:
        image = os.path.join(tmp, "gold.exr")
        pbrfit.write_image(image, pbrfit.render(TRUTH, pbrfit.default_scene(256)))
        env = dict(os.environ, PBRFIT_CACHE_DIR=os.path.join(tmp, "cache"))
        # as installed: Python's bytecode kept (pip writes it at install; an environment that
        # forbids writing it would have every run compile pbrfit's modules again, ~0.09 s)
        env.pop("PYTHONDONTWRITEBYTECODE", None)
        out["cold"], memory["cold"] = contenders.run_measured(cmd + ["fit", image], env)
        # a bare import jax after each warm run, the two measured in turn, seven times: on this
        # machine one warm run took 0.95-1.34 s within a minute, and three had left the ratio
        # to the drift
        warm, bare = [], []
        for _ in range(WARM_RUNS):
            warm.append(contenders.run_measured(cmd + ["fit", image], env))
            bare.append(contenders.run_measured([sys.executable, "-c", "import jax"], env))
        out["--help"], memory["--help"] = contenders.run_measured(cmd + ["--help"], env)
    out["warm"], memory["warm"] = float(np.median([w[0] for w in warm])), max(w[1] for w in warm)
    out["import jax"], memory["import jax"] = float(np.median([b[0] for b in bare])), max(b[1] for b in bare)
    out["warm / import jax"] = out["warm"] / out["import jax"]
    out["warm / import jax, each pair"] = [w[0] / b[0] for w, b in zip(warm, bare)]
    return out, memory


def plot_cost(path, cost, title="pbrfit.fit: time per fit"):
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, axes = plt.subplots(1, 2, figsize=(10, 4))
    work = np.array([c["work"] * c["iterations"] for c in cost], float)
    secs = np.array([c["median_s"] for c in cost])
    slope = float(np.sum(work * secs) / np.sum(work * work))        # least squares through the origin
    for ax, key, label in ((axes[0], "size", "image size (3 lights)"), (axes[1], "lights", "lights (128x128)")):
        sel = [c for c in cost if (c["lights"] == 3 if key == "size" else c["size"] == cost[1]["size"])]
        xs = [c[key] for c in sel]
        ax.plot(xs, [c["median_s"] * 1e3 for c in sel], "o-", label="measured")
        ax.plot(xs, [slope * c["work"] * c["iterations"] * 1e3 for c in sel], "k--",
                label="linear model: pixels x lights x steps")
        ax.set_xscale("log", base=2)
        ax.set_yscale("log")
        ax.set_xlabel(label)
        ax.set_ylabel("median ms per fit")
        ax.legend()
    fig.suptitle(title)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return slope


def machine() -> str:
    import platform
    cpu = platform.processor() or platform.machine()
    try:
        with open("/proc/cpuinfo") as f:
            cpu = next(line.split(":", 1)[1].strip() for line in f if line.startswith("model name"))
    except (OSError, StopIteration):
        pass
    return f"{cpu}, {os.cpu_count()} cores, {jax.devices()[0].platform}, jax {jax.__version__}"


def main():
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--quick", action="store_true", help="fewer sizes, repeats and batch fits")
    parser.add_argument("--out", default=str(REPO / "experiments" / "results" / "benchmark"))
    parser.add_argument("--no-dense", action="store_true", help="leave out the dense photograph set (3b)")
    args = parser.parse_args()
    repeats = 3 if args.quick else 7
    sizes, lights = ((64, 128, 256), (1, 3, 8)) if args.quick else ((64, 128, 256, 512), (1, 2, 3, 4, 8, 16))
    out_dir = Path(args.out)
    out_dir.mkdir(parents=True, exist_ok=True)
    report = {"machine": machine(), "quick": args.quick}

    print(f"machine: {report['machine']}\n")
    report["single"] = single = single_fit(repeats, 20.0 if args.quick else 60.0)
    print(f"1. one fit, 256x256, {single['pixels']} sphere pixels, 3 point lights, gold roughness 0.35\n")
    print(f"  {'contender':<36}{'first call s':>13}{'median s':>10}{'iters':>7}{'F0 err':>10}"
          f"{'rough err':>11}{'baseline/this':>15}")
    for r in single["rows"]:
        print(f"  {r['contender']:<36}{r['first_s']:>13.2f}{r['median_s']:>10.3f}{r['iterations']:>7}"
              f"{r['f0_error']:>10.1e}{r['roughness_error']:>11.1e}{r['baseline_over_this']:>15.1f}")
    ours = single["rows"][0]["median_s"]
    print(f"\n  Adam (optax, same residual, common start, {contenders.STEPS_PER_CALL} steps per call): seconds "
          "to each accuracy (F0 and roughness), and that time over pbrfit.fit's")
    for a in single["adam"]:
        cells = [f"{acc:g}: " + ("not reached" if a["reached"][str(acc)] is None else
                                 f"{a['reached'][str(acc)][0]:.2f} s ({a['reached'][str(acc)][0] / ours:.0f}x)")
                 for acc in single["accuracies"]]
        print(f"  lr {a['lr']:<6g} {a['steps']:>6} steps in {a['seconds']:5.1f} s, best {a['best_error']:.1e};  "
              + ";  ".join(cells))
    print("\n  one pbrfit.fit by stage (median ms): " + ", ".join(
        f"{k} {v * 1e3:.1f}" for k, v in single["stages"].items()))

    print("\n2. cost model (pbrfit.fit, gold 0.35)")
    report["cost"] = cost = cost_model(sizes, lights)
    report["cost_slope_ns_per_pixel_light_step"] = plot_cost(out_dir / "cost.png", cost) * 1e9
    report["flops"] = fl = flop_rate()
    print(f"  linear model: {report['cost_slope_ns_per_pixel_light_step']:.1f} ns per pixel x light x step")
    print(f"  residual kernel: {fl['residual_flops'] / 1e6:.1f} MFlop in {fl['residual_s'] * 1e3:.2f} ms = "
          f"{fl['residual_gflops']:.1f} GFlop/s; measured peak (matmul) {fl['peak_gflops']:.1f} GFlop/s "
          f"({100 * fl['fraction_of_peak']:.0f}%)")

    n = 256 if args.quick else 1024
    print(f"\n3. fit_batch, {n} images of 64x64 (fresh process)")
    report["batch"] = b = batched(n)
    print(f"  {b['total_s']:.1f} s in total, {b['fits_per_s']:.1f} fits/s, {b['converged']}/{n} converged, "
          f"worst error {b['worst_error']:.1e}, peak memory {b['peak_rss_gib']:.2f} GiB")

    if not args.no_dense:
        print("\n3b. a dense photograph set: 96 images, every sphere pixel (fresh processes)")
        with tempfile.TemporaryDirectory() as tmp:
            report["dense"] = d = contenders.dense_dataset(Path(tmp) / "dense", Path(__file__).resolve().parent)
        for mode in ("pbrfit", "scipy", "defaults"):
            r = d[mode]
            print(f"  {mode:<8} {r['samples']:>8} samples  {r['seconds']:7.2f} s  {r['steps']:>4} steps  "
                  f"F0 err {r['f0_error']:.1e}  rough err {r['roughness_error']:.1e}  "
                  f"peak {r['peak_rss_gib']:.2f} GiB (reading the set {r['read_s']:.1f} s, not counted)")
        print("  pbrfit's runs before and after SciPy's: " + ", ".join(f"{x:.2f} s" for x in d["pbrfit"]["runs_s"]))
        print(f"  scipy / pbrfit = {d['scipy_over_pbrfit']:.1f} (pbrfit's first call, compilation included: "
              f"{d['pbrfit']['first_s']:.2f} s, {d['scipy_over_pbrfit_first']:.1f})")
        print(f"  defaults (as pbrfit fit FOLDER: both workflows, exposure, Huber, the sphere refined): "
              f"first call {d['defaults']['first_s']:.2f} s, then {d['defaults']['seconds']:.2f} s")

    print("\n4. the command line, pbrfit fit IMAGE (256x256) as a new process")
    report["cli"], report["cli_memory_gib"] = c, mem = command_line()
    print("  " + ", ".join(f"{k} {v:.2f}" + (f" s ({mem[k]:.2f} GiB)" if k in mem else "") for k, v in c.items()
                           if not isinstance(v, list)))
    pairs = c["warm / import jax, each pair"]
    print(f"  warm / import jax, each of {WARM_RUNS} pairs: " + ", ".join(f"{r:.2f}" for r in pairs))
    (out_dir / "benchmark.json").write_text(json.dumps(report, indent=1))
    print(f"\nwrote {out_dir / 'benchmark.json'} and {out_dir / 'cost.png'}")


if __name__ == "__main__":
    main()
