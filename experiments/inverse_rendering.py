"""Inverse rendering from Python: a material and the positions of its three lights, recovered
jointly from images, by Levenberg-Marquardt (optimistix) and by Adam (optax), through the same
differentiable render.

    python experiments/inverse_rendering.py [--quick] [--out DIR]

Three noise-free images of one sphere (64x64; 32x32 with --quick), each lit by one of the
default scene's three point lights (intensities known). The unknowns: albedo RGB, metallic and
roughness (each through a sigmoid, so the solvers need no bounds) and the three lights'
positions, 14 in all, started from a grey half-metal of roughness 0.5 and lights 0.3-0.5 world
units off. Levenberg-Marquardt solves the residuals of :func:`pbrfit.fitting.image_residuals`
with ``optx.least_squares``; Adam minimises their mean square with ``optax.adam``, its
learning rate chosen by a sweep (the best of 1e-3 ... 1e-1 is reported; 1e-2 and 1e-1 with
--quick). Both are jitted and
warmed up first (the compile is not timed). Reported: the worst error of the lights (world
units) and of the material, and the time each solver takes to bring both below 1e-3.

Writes to experiments/results/inverse_rendering/: inverse_rendering.json, inverse_rendering.csv
and inverse_rendering.png (error against time, both solvers).
"""

import dataclasses
import time

import jax
import jax.numpy as jnp
import numpy as np
import optax
import optimistix as optx
from _common import finish, parse_args, print_table, write_csv, write_json

from pbrfit import Material, default_scene, render
from pbrfit.fitting import image_residuals, pixel_weights

TRUTH = {"albedo": (0.8, 0.35, 0.2), "metallic": 0.5, "roughness": 0.35}
OFFSETS = np.array([[0.3, -0.4, 0.2], [-0.35, 0.3, -0.3], [0.4, 0.3, 0.5]])
TARGET = 1e-3


def logit(x):
    return np.log(x / (1 - x))


def build(params, scene):
    """The material and the three one-light scenes of a parameter pytree."""
    m = jax.nn.sigmoid(params["u"])
    material = Material.metallic_workflow(m[:3], m[3], m[4])
    return material, [dataclasses.replace(scene, lights=(dataclasses.replace(light, position=p),))
                      for light, p in zip(scene.lights, params["lights"])]


def errors(params, truth):
    m = jax.nn.sigmoid(params["u"])
    return (float(jnp.abs(params["lights"] - truth["lights"]).max()),
            float(jnp.abs(m - jax.nn.sigmoid(truth["u"])).max()))


def main():
    args = parse_args("inverse_rendering", __doc__)
    size = 32 if args.quick else 64
    scene = default_scene(size)
    truth = {"u": jnp.asarray(logit(np.array([*TRUTH["albedo"], TRUTH["metallic"], TRUTH["roughness"]]))),
             "lights": jnp.asarray([light.position for light in scene.lights])}
    start = {"u": jnp.zeros(5), "lights": truth["lights"] + OFFSETS}
    material, scenes = build(truth, scene)
    images = [np.asarray(render(material, s)) for s in scenes]
    weight = pixel_weights(images[0], scene)

    def residuals(params, _):
        material, scenes = build(params, scene)
        return jnp.concatenate([image_residuals(material, s, im, weight) for s, im in zip(scenes, images)])

    # --- Levenberg-Marquardt through the seam ------------------------------------------------------
    solver = optx.LevenbergMarquardt(rtol=1e-10, atol=1e-10)

    def lm_solve(p, steps):
        sol = optx.least_squares(residuals, solver, p, max_steps=steps, throw=False)
        return sol.value, sol.stats["num_steps"]

    lm = jax.jit(lm_solve, static_argnums=1)
    rows, curve_lm = [], []
    for steps in (64,) if args.quick else (1, 2, 4, 8, 16, 32, 64):     # each a compiled program
        jax.block_until_ready(lm(start, steps))                    # compile, untimed
        t0 = time.perf_counter()
        value, n = jax.block_until_ready(lm(start, steps))
        seconds = time.perf_counter() - t0
        curve_lm.append((seconds, *errors(value, truth), int(n)))
    lm_seconds, lm_light, lm_material, lm_steps = curve_lm[-1]
    lm_time = next((t for t, el, em, _ in curve_lm if max(el, em) < TARGET), float("nan"))
    rows.append({"solver": "Levenberg-Marquardt (optimistix)", "setting": f"{lm_steps} steps",
                 "light_error": lm_light, "material_error": lm_material, "seconds": lm_seconds,
                 "seconds_to_1e-3": lm_time})

    # --- Adam through render ------------------------------------------------------------------------
    loss = lambda p: jnp.mean(residuals(p, None) ** 2)
    iterations = 300 if args.quick else 3000
    best = None
    for lr in (1e-2, 1e-1) if args.quick else (1e-3, 3e-3, 1e-2, 3e-2, 1e-1):
        opt = optax.adam(lr)

        @jax.jit
        def step(p, state, opt=opt):
            value, grad = jax.value_and_grad(loss)(p)
            updates, state = opt.update(grad, state, p)
            return optax.apply_updates(p, updates), state, value

        p, state = start, opt.init(start)
        jax.block_until_ready(step(p, state)[0])                       # compile, untimed
        curve, t0 = [], time.perf_counter()
        for i in range(iterations):
            p, state, _ = step(p, state)
            if i % 10 == 9 or i == iterations - 1:
                jax.block_until_ready(p)
                curve.append((time.perf_counter() - t0, *errors(p, truth), i + 1))
        final = max(curve[-1][1:3])
        if best is None or final < best[1]:
            best = (lr, final, curve)
    lr, _, curve_adam = best
    adam_time = next((t for t, el, em, _ in curve_adam if max(el, em) < TARGET), float("nan"))
    rows.append({"solver": "Adam (optax)", "setting": f"lr {lr:g}, {iterations} iterations",
                 "light_error": curve_adam[-1][1], "material_error": curve_adam[-1][2],
                 "seconds": curve_adam[-1][0], "seconds_to_1e-3": adam_time})

    print_table(rows, ["solver", "setting", ("light_error", "lights (world units)"), ("material_error", "material"),
                       "seconds", ("seconds_to_1e-3", "time to 1e-3")],
                title=f"Material and 3 light positions from 3 images ({size}x{size}), noise-free")
    ratio = adam_time / lm_time if np.isfinite(adam_time) else float("inf")
    print(f"\nConclusion: Levenberg-Marquardt reaches {TARGET:g} in {lm_time:.3g} s; Adam "
          + (f"in {adam_time:.3g} s ({ratio:.0f}x longer)" if np.isfinite(adam_time) else
             f"does not within {iterations} iterations (best error {max(curve_adam[-1][1:3]):.2g})"))

    import matplotlib.pyplot as plt
    fig, ax = plt.subplots(figsize=(6, 4))
    for curve, label in ((curve_lm, "Levenberg-Marquardt (optimistix)"), (curve_adam, f"Adam (optax, lr {lr:g})")):
        t = [c[0] for c in curve]
        ax.loglog(t, [max(c[1], c[2]) for c in curve], "o-" if curve is curve_lm else "-", label=label)
    ax.axhline(TARGET, color="grey", lw=0.8, ls="--")
    ax.set_xlabel("seconds (compiled, warm)")
    ax.set_ylabel("worst error (lights, material)")
    ax.set_title("Material + 3 light positions, jointly")
    ax.legend()
    fig.tight_layout()
    fig.savefig(args.out / "inverse_rendering.png", dpi=120)
    write_csv(args.out / "inverse_rendering.csv", rows)
    write_json(args.out / "inverse_rendering.json",
               {"size": size, "rows": rows, "lm_curve": curve_lm, "adam_curve": curve_adam, "adam_lr": lr,
                "target": TARGET, "adam_over_lm": ratio})
    finish(args, "inverse_rendering")


if __name__ == "__main__":
    main()
