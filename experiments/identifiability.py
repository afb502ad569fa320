"""Which parameters can one image of the sphere pin down, do the fit's error bars tell the
truth, and where should the lights go?

    python experiments/identifiability.py [--quick] [--out DIR]

Metallic workflow, the default scene at 64x64 unless said otherwise. Three parts:

1. Loss landscape: the sum of squared residuals of render(params) against a noise-free target
   over (roughness, metallic) and (albedo green, metallic), the other parameters at truth, in
   units of the noise variance (additive noise of 1% of the mean radiance), for an interior
   truth (a half-metal: albedo 0.7, 0.5, 0.3, metallic 0.5, roughness 0.35). On it: the
   Gauss-Newton covariance ellipses sigma^2 (J^T J)^-1 (J by jax.jacfwd of the render), the
   conditional one (other parameters held, matching the slice) and the marginal one (other
   parameters free: what a fit's stderr means), and the fits of the noisy repetitions.
2. Error bars: the same image with fresh noise (relative as pbrfit.synthetic, or additive),
   refitted per seed through an EXR file; the spread of the estimates against the mean
   FitResult.stderr (ratio 1 = honest error bars) and against the exact linearised prediction
   (the sandwich (J^T J)^-1 J^T S J (J^T J)^-1 for relative noise).
3. Lights: Fisher information J^T J / sigma^2 of directional lights, N = 1..8 spread evenly in
   azimuth at an angle theta from the view, for one image with all lights on (exposed so its
   brightest pixel is at 80% of white) or one image per light (each so exposed); noise 0.5% of
   white. Reported: the worst parameter's standard error and the D-optimal criterion
   det(F)^(-1/2p) (the geometric mean of the error ellipsoid's axes); a recommendation.

Writes to experiments/results/identifiability/: landscape.png, errorbars.png, lights.png,
errorbars.csv, lights.csv and identifiability.json.
"""

import itertools
import tempfile

import jax
import jax.numpy as jnp
import numpy as np
from _common import finish, noisy, parse_args, print_table, through_file, write_csv, write_json

from pbrfit import Material, Scene, default_scene, fit
from pbrfit.brdf import diffuse_from_metallic, f0_from_metallic
from pbrfit.geometry import LightArrays, light_arrays, pixel_geometry
from pbrfit.shading import render, shade

SIZE = 64
NAMES = ("albedo_r", "albedo_g", "albedo_b", "metallic", "roughness")
MATERIALS = {
    "half-metal": Material.metallic_workflow((0.7, 0.5, 0.3), 0.5, 0.35),
    "red plastic": Material.metallic_workflow((0.6, 0.3, 0.1), 0.0, 0.3),
    "gold": Material.from_table("gold", 0.3),
}
ADDITIVE = 0.01       # additive noise, fraction of the mean radiance on the sphere
RELATIVE = 0.01       # relative noise, fraction of each pixel's value
WHITE_NOISE = 0.005   # lights study: noise as a fraction of white


def params(m: Material) -> np.ndarray:
    return np.array([*m.albedo, m.metallic, m.roughness], np.float32)


class Model:
    """The render on the sphere's pixels as a function of the 5 metallic-workflow parameters and
    the lights (as data, so new lights never recompile)."""

    def __init__(self, scene: Scene):
        geom = pixel_geometry(scene)
        self.mask = geom.mask
        self.normal, self.position = jnp.asarray(geom.normal[geom.mask]), jnp.asarray(geom.position[geom.mask])
        self.predict = jax.jit(self._predict)
        self.jacobian = jax.jit(lambda p, lights: jax.jacfwd(self._predict)(p, lights).reshape(-1, 5))
        self.ssr = jax.jit(jax.vmap(lambda p, lights, target: jnp.sum(jnp.square(self._predict(p, lights) - target)),
                                    in_axes=(0, None, None)))

    def _predict(self, p, lights):
        albedo, m, r = p[:3], p[3], p[4]
        return shade(self.normal, self.position, lights, f0_from_metallic(albedo, m),
                     diffuse_from_metallic(albedo, m), r)


def lights_of(scene):
    return LightArrays(*(None if a is None else jnp.asarray(a) for a in light_arrays(scene)))


# --- 1. landscape ------------------------------------------------------------------------------

def ellipse(cov2, centre, level):
    vals, vecs = np.linalg.eigh(cov2)
    t = np.linspace(0, 2 * np.pi, 200)
    pts = vecs @ (np.sqrt(np.maximum(vals, 0) * level)[:, None] * np.stack([np.cos(t), np.sin(t)]))
    return centre[:, None] + pts


def landscape(model, lights, truth, sigma, reps, n_grid, out):
    import matplotlib.pyplot as plt
    p0 = params(truth)
    target = model.predict(jnp.asarray(p0), lights)
    jac = np.asarray(model.jacobian(jnp.asarray(p0), lights), np.float64)
    jtj = jac.T @ jac
    cov = sigma ** 2 * np.linalg.inv(jtj)
    pairs = [(4, 3, "roughness", (0.05, 1.0)), (1, 3, "albedo (green)", (0.0, 1.0))]
    fig, axes = plt.subplots(2, 2, figsize=(11, 9.5), constrained_layout=True)
    info = {}
    for col, (ix, iy, xlabel, xrange) in enumerate(pairs):
        sub = [ix, iy]
        cond = sigma ** 2 * np.linalg.inv(jtj[np.ix_(sub, sub)])
        marg = cov[np.ix_(sub, sub)]
        centre = p0[sub].astype(np.float64)
        half = 4.5 * np.sqrt(np.diag(marg))
        for row, (xr, yr) in enumerate([(xrange, (0.0, 1.0)),
                                        ((centre[0] - half[0], centre[0] + half[0]),
                                         (centre[1] - half[1], centre[1] + half[1]))]):
            xs, ys = np.linspace(*xr, n_grid), np.linspace(*yr, n_grid)
            grid = np.tile(p0, (n_grid * n_grid, 1))
            gx, gy = np.meshgrid(xs, ys)
            grid[:, ix], grid[:, iy] = gx.ravel(), gy.ravel()
            grid[:, [ix, iy]] = np.clip(grid[:, [ix, iy]], 0.0, 1.0)
            ssr = [np.asarray(model.ssr(jnp.asarray(grid[k:k + 256], jnp.float32), lights, target))
                   for k in range(0, len(grid), 256)]
            chi2 = np.concatenate(ssr).reshape(n_grid, n_grid) / sigma ** 2
            ax = axes[row, col]
            im = ax.pcolormesh(xs, ys, np.log10(1.0 + chi2), cmap="viridis", shading="auto")
            fig.colorbar(im, ax=ax, label="log10(1 + SSR / sigma^2)")
            if row == 0:
                ax.contour(xs, ys, np.log10(1.0 + chi2), levels=8, colors="white", linewidths=0.5, alpha=0.6)
                ax.plot(*centre, "r*", ms=12, label="truth")
                ax.set_title(f"{xlabel} x metallic, full range")
            else:
                ax.contour(xs, ys, chi2, levels=[2.30, 6.18], colors="white", linewidths=1.2)
                for level, ls in ((2.30, "-"), (6.18, ":")):
                    ax.plot(*ellipse(cond, centre, level), "C1", ls=ls, lw=1.5,
                            label="conditional GN ellipse (others held)" if ls == "-" else None)
                    ax.plot(*ellipse(marg, centre, level), "C3", ls=ls, lw=1.5,
                            label="marginal GN ellipse (others free)" if ls == "-" else None)
                est = np.array([[r["p"][ix], r["p"][iy]] for r in reps])
                ax.plot(*est.T, "w.", ms=5, label=f"fits of {len(reps)} noisy images")
                se = np.array([[r["se"][ix], r["se"][iy]] for r in reps]).mean(0)
                ax.errorbar(*centre, xerr=se[0], yerr=se[1], color="k", capsize=4, label="mean FitResult.stderr")
                ax.plot(*centre, "r*", ms=12)
                ax.set_xlim(xr)
                ax.set_ylim(yr)
                ax.ticklabel_format(useOffset=False, style="plain")
                ax.locator_params(nbins=5)
                ax.set_title("zoom: contours SSR/sigma^2 = 2.30, 6.18 (68%, 95%)", fontsize=9)
                ax.legend(fontsize=7, loc="upper right")
            ax.set_xlabel(xlabel)
            ax.set_ylabel("metallic")
        corr = marg[0, 1] / np.sqrt(marg[0, 0] * marg[1, 1])
        info[f"{NAMES[ix]}/metallic"] = {
            "conditional_se": np.sqrt(np.diag(cond)).tolist(), "marginal_se": np.sqrt(np.diag(marg)).tolist(),
            "marginal_correlation": float(corr),
            "inflation": (np.sqrt(np.diag(marg)) / np.sqrt(np.diag(cond))).tolist()}
    fig.suptitle(f"Loss landscape, half-metal (albedo 0.7, 0.5, 0.3, metallic 0.5, roughness 0.35), default scene "
                 f"{SIZE}x{SIZE}, additive noise sigma = {ADDITIVE:.0%} of the mean radiance", fontsize=10)
    fig.savefig(out / "landscape.png", dpi=100)
    plt.close(fig)
    return info


# --- 2. error bars -----------------------------------------------------------------------------

def repetitions(model, lights, scene, name, truth, kind, seeds, tmp):
    clean = render(truth, scene)
    on = pixel_geometry(scene).mask
    sigma = ADDITIVE * float(clean[on].mean())
    reps = []
    for s in seeds:
        if kind == "relative":
            img = noisy(clean, RELATIVE, s)
        else:
            img = (clean + sigma * np.random.default_rng(s).normal(size=clean.shape)).astype(np.float32)
        res = fit(through_file(img, "exr", tmp), scene, model="metallic")
        se = res.stderr
        reps.append({"p": params(res.material).astype(float).tolist(),
                     "se": [_num(v) for v in (*se["albedo"], se["metallic"], se["roughness"])],
                     "f0": list(res.f0), "f0_se": [_num(v) for v in se["f0"]]})
    # the exact linearised spread for this noise
    p0 = jnp.asarray(params(truth))
    jac = np.asarray(model.jacobian(p0, lights), np.float64)
    a = np.linalg.inv(jac.T @ jac)
    if kind == "relative":
        y = np.asarray(model.predict(p0, lights), np.float64).ravel()
        theory = np.sqrt(np.diag(a @ (jac.T * (RELATIVE * y) ** 2) @ jac @ a))
    else:
        theory = sigma * np.sqrt(np.diag(a))
    return reps, theory, sigma


def _num(v):
    return np.nan if v is None else float(v)


def errorbar_rows(name, truth, kind, reps, theory):
    p_true = params(truth)
    est, se = np.array([r["p"] for r in reps]), np.array([r["se"] for r in reps], float)
    rows = []
    for i, pname in enumerate(NAMES):
        at_bound = pname != "roughness" and p_true[i] in (0.0, 1.0)
        emp = float(np.std(est[:, i], ddof=1))
        pred = float(np.nanmean(se[:, i]))
        rows.append({"material": name, "noise": kind, "parameter": pname, "truth": float(p_true[i]),
                     "bias": float(est[:, i].mean() - p_true[i]), "empirical_std": emp, "mean_stderr": pred,
                     "linearised_std": float(theory[i]), "ratio": emp / pred if pred > 0 else np.nan,
                     "ratio_to_linearised": emp / theory[i], "at_bound": at_bound, "seeds": len(reps)})
    return rows


def plot_errorbars(rows, out):
    import matplotlib.pyplot as plt
    groups = list(dict.fromkeys((r["material"], r["noise"]) for r in rows))
    fig, ax = plt.subplots(figsize=(10, 4.2), constrained_layout=True)
    width = 0.8 / len(groups)
    for g, (mat, kind) in enumerate(groups):
        sel = [r for r in rows if (r["material"], r["noise"]) == (mat, kind)]
        x = np.arange(len(NAMES)) + (g - (len(groups) - 1) / 2) * width
        ratio = [np.nan if r["at_bound"] else r["ratio"] for r in sel]
        ax.bar(x, ratio, width, label=f"{mat}, {kind} noise", color=f"C{g}", alpha=0.85)
        ax.plot(x, [np.nan if r["at_bound"] else r["linearised_std"] / r["mean_stderr"] for r in sel], "k_", ms=10)
    n = rows[0]["seeds"]
    band = 1 / np.sqrt(2 * (n - 1))
    ax.axhspan(1 - 2 * band, 1 + 2 * band, color="grey", alpha=0.2, label=f"1 +- 2 s.e. of a std from {n} seeds")
    ax.axhline(1, color="k", lw=0.8)
    ax.set_xticks(range(len(NAMES)), NAMES)
    ax.set_ylabel("empirical std / mean FitResult.stderr")
    ax.set_title("Do the error bars tell the truth?  (black ticks: exact linearised std / stderr; "
                 "metallic at a bound left out)", fontsize=9)
    ax.legend(fontsize=7, ncol=2)
    fig.savefig(out / "errorbars.png", dpi=110)
    plt.close(fig)


# --- 3. lights ---------------------------------------------------------------------------------

MAX_LIGHTS = 8


def light_set(n, theta_deg, on=None):
    """``n`` directional lights at ``theta`` from the view, evenly in azimuth (the first one
    above), padded with dark lights to MAX_LIGHTS; ``on`` keeps only that light lit."""
    t = np.radians(theta_deg)
    phi = np.pi / 2 + 2 * np.pi * np.arange(n) / n
    vec = np.zeros((MAX_LIGHTS, 3), np.float32)
    vec[:, 2] = 1.0
    vec[:n] = np.stack([np.sin(t) * np.cos(phi), np.sin(t) * np.sin(phi), np.full(n, np.cos(t))], 1)
    power = np.zeros((MAX_LIGHTS, 3), np.float32)
    power[:n] = 1.0
    if on is not None:
        power[np.arange(MAX_LIGHTS) != on] = 0.0
    return LightArrays(jnp.asarray(vec), jnp.asarray(power), jnp.zeros(MAX_LIGHTS, jnp.float32))


def scaled(lights, gain):
    return lights._replace(power=lights.power * gain)


def fisher(model, p0, lights_list):
    """Sum over images of J^T J / sigma^2, each image exposed to peak at 0.8 of white."""
    f = np.zeros((5, 5))
    for lights in lights_list:
        gain = 0.8 / float(jnp.max(model.predict(p0, lights)))
        jac = np.asarray(model.jacobian(p0, scaled(lights, gain)), np.float64)
        f += jac.T @ jac / WHITE_NOISE ** 2
    return f


def criteria(f):
    cov = np.linalg.inv(f)
    se = np.sqrt(np.diag(cov))
    sign, logdet = np.linalg.slogdet(f)
    return se, float(np.exp(-logdet / (2 * len(f)))) if sign > 0 else np.inf


def light_study(model, counts, thetas, default_lights):
    rows = []
    for name, truth in MATERIALS.items():
        p0 = jnp.asarray(params(truth))
        configs = [(mode, n, th) for mode in ("one image", "one image per light") for n in counts for th in thetas]
        configs.append(("one image", "default", "default"))
        for mode, n, th in configs:
            if n == "default":
                lights = [default_lights]
            elif mode == "one image":
                lights = [light_set(n, th)]
            else:
                lights = [light_set(n, th, on=k) for k in range(n)]
            se, d = criteria(fisher(model, p0, lights))
            worst = int(np.argmax(se))
            rows.append({"material": name, "mode": mode, "lights": n, "theta": th, "worst_stderr": float(se[worst]),
                         "worst_parameter": NAMES[worst], "d_optimal": d,
                         **{f"se_{k}": float(v) for k, v in zip(NAMES, se)}})
    return rows


def recommend(rows, counts, thetas):
    """Per mode: the configuration whose worst-parameter stderr, relative to the best for each
    material, is smallest in the worst material (robust over materials)."""
    out = {}
    for mode in ("one image", "one image per light"):
        sel = [r for r in rows if r["mode"] == mode and r["lights"] != "default"]
        best = {m: min(r["worst_stderr"] for r in sel if r["material"] == m) for m in MATERIALS}
        score = {}
        for r in sel:
            key = (r["lights"], r["theta"])
            score[key] = max(score.get(key, 0.0), r["worst_stderr"] / best[r["material"]])
        n, th = min(score, key=score.get)
        per_n = {}
        for k in sorted({n for n, _ in score}):
            cand = {t: score[(k, t)] for t in thetas if (k, t) in score}
            t_best = min(cand, key=cand.get)
            per_n[k] = {"best_theta": t_best, "penalty": cand[t_best],
                        "theta_within_1.5x": [t for t, v in cand.items() if v <= 1.5 * cand[t_best]]}
        out[mode] = {"lights": n, "theta": th, "penalty": score[(n, th)], "per_count": per_n}
    return out


def plot_lights(rows, counts, thetas, out):
    import matplotlib.pyplot as plt
    from matplotlib.colors import LogNorm
    modes = ("one image", "one image per light")
    fig, axes = plt.subplots(2, len(MATERIALS), figsize=(4.3 * len(MATERIALS), 7), squeeze=False,
                             constrained_layout=True)
    vals = [r["worst_stderr"] for r in rows if np.isfinite(r["worst_stderr"])]
    norm = LogNorm(min(vals), max(vals))
    abbrev = {"albedo_r": "aR", "albedo_g": "aG", "albedo_b": "aB", "metallic": "m", "roughness": "r"}
    for (a, mode), (b, mat) in itertools.product(enumerate(modes), enumerate(MATERIALS)):
        ax = axes[a, b]
        m = np.full((len(counts), len(thetas)), np.nan)
        lab = {}
        for r in rows:
            if r["mode"] == mode and r["material"] == mat and r["lights"] in counts:
                i, j = counts.index(r["lights"]), thetas.index(r["theta"])
                m[i, j], lab[i, j] = r["worst_stderr"], abbrev[r["worst_parameter"]]
        im = ax.imshow(m, norm=norm, cmap="magma_r", aspect="auto")
        for (i, j), text in lab.items():
            ax.text(j, i, f"{m[i, j]:.1e}\n{text}", ha="center", va="center", fontsize=6,
                    color="white" if m[i, j] > np.sqrt(norm.vmin * norm.vmax) else "black")
        ax.set_xticks(range(len(thetas)), [f"{t}" for t in thetas])
        ax.set_yticks(range(len(counts)), [str(n) for n in counts])
        ax.set_xlabel("light angle from the view (degrees)")
        ax.set_ylabel("number of lights")
        ax.set_title(f"{mat}: {mode}", fontsize=9)
    fig.colorbar(im, ax=axes, shrink=0.6, label="worst parameter's standard error (label: which)")
    fig.suptitle(f"Where to put the lights: Fisher information of directional lights, {SIZE}x{SIZE}, "
                 f"noise {WHITE_NOISE:.1%} of white, each image exposed to peak at 80%", fontsize=10)
    fig.savefig(out / "lights.png", dpi=100)
    plt.close(fig)


def main():
    args = parse_args("identifiability", __doc__)
    seeds = range(12) if args.quick else range(40)
    counts, thetas = ((1, 3, 6), (15, 45, 75)) if args.quick else ((1, 2, 3, 4, 6, 8), (0, 15, 30, 45, 60, 75))
    mats = ("half-metal",) if args.quick else tuple(MATERIALS)
    scene = default_scene(SIZE)
    model = Model(scene)
    lights = lights_of(scene)
    check = np.abs(np.asarray(model.predict(jnp.asarray(params(MATERIALS["gold"])), lights))
                   - render(MATERIALS["gold"], scene)[model.mask]).max()
    assert check < 1e-4, f"the study's render differs from pbrfit.render by {check}"

    rows, reps_by = [], {}
    with tempfile.TemporaryDirectory() as tmp:
        for (i, name), kind in itertools.product(enumerate(mats), ("relative", "additive")):
            reps, theory, sigma = repetitions(model, lights, scene, name, MATERIALS[name], kind,
                                              [1000 * i + 100 * (kind == "additive") + s for s in seeds], tmp)
            reps_by[name, kind] = (reps, sigma)
            rows += errorbar_rows(name, MATERIALS[name], kind, reps, theory)
    write_csv(args.out / "errorbars.csv", rows)
    plot_errorbars(rows, args.out)
    reps, sigma = reps_by["half-metal", "additive"]
    land = landscape(model, lights, MATERIALS["half-metal"], sigma, reps, 41 if args.quick else 81, args.out)

    light_rows = light_study(model, counts, thetas, lights)
    write_csv(args.out / "lights.csv", light_rows)
    plot_lights(light_rows, counts, thetas, args.out)
    rec = recommend(light_rows, counts, thetas)

    free = [r for r in rows if not r["at_bound"]]
    # the headline: the interior truth, where no bound pins any parameter (Gauss-Newton's own case)
    ratio = {kind: float(np.median([r["ratio"] for r in free if r["noise"] == kind and r["material"] == "half-metal"]))
             for kind in ("relative", "additive")}
    write_json(args.out / "identifiability.json", {
        "size": SIZE, "seeds": len(seeds), "errorbar_ratio": ratio,
        "errorbar_ratio_all": float(np.median([r["ratio"] for r in free])),
        "errorbars": rows, "landscape": land, "lights": light_rows, "recommendation": rec,
        "figures": ["landscape.png", "errorbars.png", "lights.png"], "quick": args.quick})

    print_table(rows, ["material", "noise", "parameter", "truth", "bias", ("empirical_std", "emp. std"),
                       ("mean_stderr", "stderr"), ("linearised_std", "lin. std"), "ratio", "at_bound"],
                f"Do the error bars tell the truth? ({len(seeds)} noisy images each; ratio = emp. std / mean stderr)")
    print(f"median ratio, half-metal (interior truth): relative noise {ratio['relative']:.2f}, "
          f"additive noise {ratio['additive']:.2f}; all parameters off the bounds: "
          f"{float(np.median([r['ratio'] for r in free])):.2f}")
    for pair, v in land.items():
        print(f"landscape {pair}: marginal correlation {v['marginal_correlation']:+.2f}; freeing the other "
              f"parameters inflates the errors x{v['inflation'][0]:.1f}, x{v['inflation'][1]:.1f}")
    default = [r for r in light_rows if r["lights"] == "default"]
    print_table([r for r in light_rows if r["mode"] == "one image" and r["material"] == "half-metal"
                 and r["lights"] != "default"] + default,
                ["material", "mode", "lights", "theta", ("worst_stderr", "worst se"), ("worst_parameter", "worst"),
                 ("d_optimal", "D-opt se")],
          "Lights (half-metal, one image; default = pbrfit's default scene, all materials)")
    print("\nRecommendation for light placement:")
    for mode, r in rec.items():
        print(f"  {mode}: {r['lights']} lights at {r['theta']} degrees from the view, spread evenly in azimuth "
              f"(worst-parameter error within x{r['penalty']:.2f} of the best for every material).")
        for n, v in r["per_count"].items():
            print(f"    {n} light(s): best at {v['best_theta']} deg (x{v['penalty']:.2f} of the best); "
                  f"within 1.5x of that: {v['theta_within_1.5x']} deg")
    one, per = rec["one image"]["per_count"], rec["one image per light"]["per_count"]
    n_max = max(one)
    flat = sorted(set.intersection(*(set(v["theta_within_1.5x"]) for v in per.values())))
    print(f"  So: in one image, lights at the camera (0 deg) add nothing (they coincide) and one light costs "
          f"x{one[min(one)]['penalty']:.1f}; spread {n_max} lights at {one[n_max]['theta_within_1.5x']} deg. With one "
          f"image per light the count of images matters (1 vs {n_max}: x{per[min(per)]['penalty']:.1f}) far more than "
          f"the angle ({flat} deg all within 1.5x of the best), so prefer more images over careful placement; "
          "distinct directions "
          f"still guard against model error.")
    finish(args, "identifiability")


if __name__ == "__main__":
    main()
