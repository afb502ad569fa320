"""Which solver choices make a fit fastest at equal accuracy? pbrfit's Levenberg-Marquardt
against the alternatives it could have taken, each from pbrfit's own profile start, on the same
samples, with the same tolerances and active set of bounds:

- **normal equations** (pbrfit): ``J^T J`` and ``J^T r`` summed from the Jacobian's tangents
  when a point is accepted (never the Jacobian held whole), each trial step a small solve of
  a ``P x P`` system (Gauss-Jordan elimination), a trial point one pass of the residuals;
- **QR once per accepted point**: optimistix's Gauss-Newton step (every trial point
  linearised), the Jacobian materialised and factorised by pbrfit.fitting.solver's Householder
  QR when a point is accepted, each trial step solved on the small ``R``;
- **optimistix's damped step**: ``[J; sqrt(lambda) I]`` factorised by lineax's (LAPACK) QR at
  every trial step (what ``optimistix.LevenbergMarquardt`` does by default);
- **reverse-mode Jacobian** (``jac="bwd"``, with the QR step) instead of forward mode (5
  parameters, ~10^5 residuals);
- **subsampled, then polished**: the solve on every 4th pixel, then on all of them from there.

    python experiments/solver_choices.py [--quick] [--out DIR]

Noise-free gold at roughness 0.35 and a sharp red plastic (roughness 0.15), 128x128 (64x64
with --quick), three lights, metallic workflow. Prints a table and writes ``solver_choices.json``
under ``experiments/results/solver_choices/``.
"""

from __future__ import annotations

import json
import sys
from pathlib import Path

HERE = Path(__file__).resolve().parent
sys.path.insert(0, str(HERE))

import benchmark  # noqa: E402
import jax  # noqa: E402
import numpy as np  # noqa: E402
from _common import parse_args  # noqa: E402

import pbrfit  # noqa: E402

F = benchmark.F
MATERIALS = {"gold 0.35": benchmark.TRUTH,
             "red plastic 0.15": pbrfit.Material.metallic_workflow((0.8, 0.2, 0.1), 0.0, 0.15)}
TOL = dict(model="metallic", geometry="schlick-ggx", scale="none", max_steps=256,
           rtol=np.float32(1e-4), atol=np.float32(1e-5))


def solve(start, batch, **choice):
    """The bounded solve (pbrfit's active set) of one fit: (parameters, steps, result code)."""
    p, _, result, steps = F.solve_bounded(start[None], *batch, **TOL, **choice)
    return p[0], int(steps[0]), int(result[0])


def subsampled_then_polished(start, batch, every=4):
    coarse = jax.tree_util.tree_map(lambda x: x[..., ::every], batch)
    p, steps, _ = solve(start, coarse)
    p, more, result = solve(p.astype(np.float32), batch)
    return p, steps + more, result


#: choice -> (solve, runs after the first: the reverse-mode Jacobian, one backward pass per
#: residual, takes about a minute per solve at 128x128 and is run once)
CHOICES = {
    "normal equations (pbrfit)": (lambda s, b: solve(s, b), None),
    "QR once per accepted point": (lambda s, b: solve(s, b, descent="qr-once"), None),
    "optimistix's damped step (lineax QR per trial)": (lambda s, b: solve(s, b, descent="lineax-qr"), None),
    "reverse-mode Jacobian": (lambda s, b: solve(s, b, jac="bwd", descent="qr-once"), 0),
    "every 4th pixel, then all": (subsampled_then_polished, None),
}


def main():
    args = parse_args("solver_choices", __doc__, quick_help="64x64, 3 repeats (< 1 min)")
    size, repeats = (64, 3) if args.quick else (128, 15)
    scene = pbrfit.default_scene(size)
    idx, inc = benchmark.samples(scene)
    rows = []
    print(f"{size}x{size}, {len(idx)} sphere pixels, 3 lights, median of {repeats} runs after compilation "
          f"(reverse mode: its one run, compilation included)\n")
    print(f"  {'material':<18}{'choice':<50}{'median ms':>10}{'steps':>7}{'F0 err':>10}{'rough err':>11}")
    for name, material in MATERIALS.items():
        target = pbrfit.render(material, scene).reshape(-1, 3)[idx]
        batch = benchmark.solver_inputs(target, inc)
        start = benchmark.profile_start(batch).astype(np.float32)
        for choice, (run, runs) in CHOICES.items():
            (p, steps, result), first_s, median_s = benchmark.timed(lambda: run(start, batch),
                                                                    repeats if runs is None else runs)
            f0_err, rough_err = benchmark.errors(p, material)
            rows.append(dict(material=name, choice=choice, median_s=median_s, first_s=first_s, steps=steps,
                             converged=result == 0, f0_error=f0_err, roughness_error=rough_err))
            print(f"  {name:<18}{choice:<50}{median_s * 1e3:>10.1f}{steps:>7}{f0_err:>10.1e}{rough_err:>11.1e}",
                  flush=True)
    for r in rows:
        ours = next(o for o in rows if o["material"] == r["material"] and o["choice"] == next(iter(CHOICES)))
        r["time_over_pbrfit"] = r["median_s"] / ours["median_s"]
    (args.out / "solver_choices.json").write_text(json.dumps(dict(pixels=int(len(idx)), repeats=repeats,
                                                                  rows=rows), indent=1))
    print(f"\nwrote {args.out / 'solver_choices.json'}")


if __name__ == "__main__":
    main()
