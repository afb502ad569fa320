"""Standard errors, correlations and what the images leave undetermined.

The sandwich covariance ``(J^T J)^-1 (sum_i w_i J_i^T J_i) (J^T J)^-1`` in the physical
parameters and ``log k`` (the camera scale), over the ``n`` residuals ``r_i`` with Jacobian rows
``J_i``, propagated to F0, the diffuse colour, alpha, the exposure and the white balance. Each
residual weighs by its own square, ``w_i = (r_i / (1 - h_i))^2`` with ``h_i`` its leverage (HC3,
:func:`~pbrfit.fitting.objective.sandwich_weights`; the leverage undoes the fit's shrinking of
the residuals, so no ``n / (n - P)`` on top, as in the per-pixel maps), not by the pooled
variance of the Gauss-Newton covariance ``sigma^2 (J^T J)^-1``: a camera's noise grows with the
signal, the highlight that decides the roughness is the brightest and noisiest part of the
image, and a sharp highlight's few pixels decide it alone. Under noise proportional to the
signal the Gauss-Newton standard error of gold's roughness was 8 times too small at roughness
0.35 and 98 times at 0.1 (``tests/test_uncertainty.py``); under the same noise everywhere the
two agree. The correlations are the Gauss-Newton covariance's: how the images tie the
parameters, whatever the noise. Warnings are returned as codes with their details;
:func:`pbrfit.report.warning_text` says them in words.
"""

from __future__ import annotations

import numpy as np

from ..report import label
from .options import CAMERA_SCALES, PARAMETRISATIONS

__all__ = ["ADRIFT_SE", "CORRELATION_SHOWN", "FLOAT32_CONDITION", "TRADE_OFF", "TRADE_OFF_SE", "float32_enough",
           "from_optimum", "gram", "leverages", "standard_errors", "summed_gram"]

#: Correlations reported in a result.
CORRELATION_SHOWN = 0.9
#: A trade-off the images cannot resolve: a correlation above TRADE_OFF between two parameters
#: of which one has a standard error above TRADE_OFF_SE (in its own units: parameters in [0, 1],
#: the camera scale in log units). Correlated but well determined (a clean image: every
#: standard error ~0) is no trade-off.
TRADE_OFF = 0.98
TRADE_OFF_SE = 0.02
#: A parameter held on a bound whose standard error as if free is above this (its whole range,
#: in [0, 1]) is held there by the box alone, not by the images: its trade-offs with metallic
#: and roughness are warned of. A plastic fitted with a white balance (the metallic workflow's
#: colours and the channel scales are then one unknown but for the Fresnel's edge): red albedo
#: held at 1, ± 5.5 as if free, correlation 1.00 with metallic, and metallic 0.023 ± 0.00006
#: for 0, "identifiable". Gold under an unknown exposure holds its red albedo at 1 so too, but
#: what it trades with there is its other colours and the exposure, as one scale: the bound
#: fixes that as a convention (its green albedo ± 0.002 with the red held). Rough gold's diffuse
#: held at 0 in an F82 fit, ± 0.022 as if free, is pinned by its bound.
ADRIFT_SE = 1.0
#: The largest scaled condition number of a float32 ``J^T J`` that is inverted as it is (see
#: :func:`float32_enough`).
FLOAT32_CONDITION = 1e4


def gram(jac, rows: int = 1 << 14, by=None) -> np.ndarray:
    """``J^T J`` in float64 of a Jacobian ``(M, Q)``, a block of ``rows`` at a time: no float64
    copy of a dense set's Jacobian (millions of rows), and as fast (blocks of 2^14 rows, 0.4 MB
    in float64, stay in the cache: 4.7 M rows 51 ms, where blocks of 2^16 took 72). With ``by``
    ``(M,)``, ``sum_i by_i^2 J_i^T J_i`` instead (the sandwich's middle sum)."""
    jac = np.asarray(jac)
    out = np.zeros((jac.shape[1], jac.shape[1]))
    for i in range(0, len(jac), rows):
        block = jac[i:i + rows].astype(np.float64)
        if by is not None:
            block *= by[i:i + rows, None]
        out += block.T @ block
    return out


def leverages(jac, inverse, rows: int = 1 << 14) -> np.ndarray:
    """Each row's leverage ``J_i (J^T J)^-1 J_i^T`` (float64) of a Jacobian ``(M, Q)``, given
    ``(J^T J)^-1``, a block of ``rows`` at a time (as :func:`gram`)."""
    jac = np.asarray(jac)
    out = np.empty(len(jac))
    for i in range(0, len(jac), rows):
        block = jac[i:i + rows].astype(np.float64)
        out[i:i + rows] = np.einsum("ip,ip->i", block @ inverse, block)
    return out


def summed_gram(parts) -> np.ndarray:
    """``J^T J`` from its parts' float32 Grams ``(C, Q, Q)``
    (:func:`pbrfit.fitting.objective.evaluate_gram`), summed in float64 and made symmetric."""
    total = np.asarray(parts, np.float64).sum(0)
    return (total + total.T) / 2


def _scaled(jtj):
    """The columns ``J`` constrains (a nonzero column), their norms and their ``J^T J`` scaled
    to a unit diagonal."""
    d = np.sqrt(np.maximum(np.diag(jtj), 0.0))
    free = d > 1e-9 * d.max() if d.size and d.max() > 0 else np.zeros(len(d), bool)
    return free, d, _block(jtj, d, free)


def _block(jtj, d, keep):
    """The rows and columns ``keep`` of ``J^T J``, scaled by the column norms ``d`` to a unit diagonal."""
    return jtj[np.ix_(keep, keep)] / np.outer(d[keep], d[keep])


def from_optimum(jtj, grad, held, cost: float, n_res: int, meat=None):
    """``(distance, step, decrease)``: how far a fit's parameters lie from the optimum of its own
    Gauss-Newton model, in standard errors (at the optimum 0, up to rounding; 1 is about one),
    that model's step to it in the parameters (0 where ``held``) and the decrease of the cost
    it promises, ``g^T (J^T J)^-1 g``. ``jtj`` is the fit's ``J^T J`` in its parameters and
    ``log k`` (:func:`standard_errors`' units), ``grad`` its cost gradient ``J^T r`` in the
    parameters in the same units (``log k``'s is 0: the scale is solved in closed form),
    ``held`` the parameters held on their bounds. The distance is the step measured by the
    sandwich covariance ``(J^T J)^-1 M (J^T J)^-1`` of the standard errors, ``sqrt(g^T M^-1 g)``,
    given its middle sum ``meat`` ``M``; without it (or where ``M`` cannot be inverted), by the
    Gauss-Newton one, ``sqrt(g^T (J^T J)^-1 g / sigma^2)`` (the Newton decrement in units of
    the noise). Under noise that grows with the signal the Gauss-Newton units are the dim
    pixels' and far too small for the highlight's parameters: 21 of 60 fits of gold at
    roughness 0.1 under 1 % noise (64x64) were put 14-80 of them from an optimum that solving
    again did not find, a false warning. ``(None, None, None)`` where ``J^T J`` cannot be inverted."""
    n_p = len(grad)
    g = np.concatenate([np.where(held, 0.0, grad), np.zeros(len(jtj) - n_p)])
    keep = np.concatenate([~np.asarray(held, bool), np.ones(len(jtj) - n_p, bool)])
    free, d, sub = _scaled(jtj)
    free &= keep
    sub = _block(jtj, d, free)
    sigma2 = cost / max(n_res - len(jtj), 1)
    if not free.any() or not sigma2 > 0:
        return None, None, None
    w, v = np.linalg.eigh(sub)          # (a 5x5 to 10x10: its eigenvalues say whether it can be inverted)
    if not w[0] > 1e-12 * w[-1]:
        return None, None, None
    gs = g[free] / d[free]
    x = (v @ ((v.T @ gs) / w)) / d[free]          # (J^T J)^-1 g on the free ones
    step = np.zeros(len(jtj))
    step[free] = -x
    decrease = max(float(g[free] @ x), 0.0)
    dist = np.sqrt(decrease / sigma2)
    if meat is not None:
        wm, vm = np.linalg.eigh(_block(meat, d, free))
        if wm[0] > 1e-12 * wm[-1]:
            dist = np.sqrt(max(float(gs @ (vm @ ((vm.T @ gs) / wm))), 0.0))
    return float(dist), step[:n_p], decrease


def float32_enough(jtj) -> bool:
    """Whether a ``J^T J`` of float32 products is accurate enough to invert: its scaled
    condition number below :data:`FLOAT32_CONDITION`. Each part's float32 sum is off by ~1e-6
    of its terms, and an inverse's relative error is about the condition number times that:
    1 % at most below the bound. Above it (strongly correlated parameters, a singular ``J^T J``)
    the standard errors need float64 products of the Jacobian's columns."""
    free, _, sub = _scaled(jtj)
    return not free.any() or bool(np.linalg.cond(sub) < FLOAT32_CONDITION)


def _covariance(jtj, d, keep, meat, bread, cost: float, dof: int):
    """``(cov, inv)``: the covariance of the parameters ``keep`` (the rest held: NaN in their
    rows and columns), the sandwich's with ``meat`` (its bread ``bread``'s block where given and
    invertible, else ``jtj``'s), else the Gauss-Newton one from the ``cost``; and ``jtj``'s block
    inverted, scaled to a unit diagonal (the correlations). ``(None, None)`` where that block is
    singular."""
    sub = _block(jtj, d, keep)
    if not keep.any() or not np.linalg.cond(sub) < 1e12:
        return None, None
    inv = np.linalg.inv(sub)
    if meat is None:
        scaled_cov = cost / dof * inv
    else:
        outer = inv
        if bread is not None:
            bent = _block(bread, d, keep)
            if np.linalg.cond(bent) < 1e12:
                outer = np.linalg.inv(bent)
        scaled_cov = outer @ (meat[np.ix_(keep, keep)] / np.outer(d[keep], d[keep])) @ outer
    cov = np.full_like(jtj, np.nan)
    cov[np.ix_(keep, keep)] = scaled_cov / np.outer(d[keep], d[keep])
    return cov, inv


def standard_errors(model, scale, p, k, jtj, cost, n_res, d_shading, meat=None, held=None, bread=None,
                    pinned=None):
    """``(stderr, correlations, warnings)``: the standard errors of the parameters and of F0,
    diffuse, alpha and the camera scale; the correlations above :data:`CORRELATION_SHOWN`; and
    warnings ``(code, details)`` about what the images do not determine, from ``jtj``, the
    float64 ``J^T J`` of the weighted residuals in the parameters and ``log k``, and ``meat``,
    their ``sum_i w_i J_i^T J_i`` (the sandwich covariance; without it, the Gauss-Newton one
    from the ``cost``), whose bread is ``bread`` where given (a robust loss's Hessian:
    :func:`~pbrfit.fitting.robust.robust_bend`), else ``jtj``. A standard error is None for a
    parameter the images do not constrain (its Jacobian column is zero), and for all of them
    when the rest of ``J^T J`` is singular.

    ``held`` (``(P,)`` bool) marks the parameters on a bound of their box, which the fit held
    there. The others' standard errors are taken with them held, as the fit took them: gold's
    green and blue albedo, with its red albedo and metallic on their bound 1, scatter 1.5-1.8
    times the errors taken with every parameter free (60 noisy fits), and as those taken with
    them held. A held parameter's own standard error is taken as if it were free (how far the
    images would let it move), and so is that of a value that depends on one (a metal's F0 and
    diffuse colour, through its metallic); None where ``J^T J`` is singular in the held ones (a
    white metal: albedo 1 and metallic 1 move F0 alike, and the box alone pins them). A
    roughness held on its lower bound has none either: the highlight is sharper than the fit
    reaches (a warning says so), and the cost's curvature there says nothing of how far beyond
    the bound the truth lies (gold at roughness 0.02 gave roughness 0.0316 ± 1.24, and every
    albedo trading off with the others). ``pinned`` ``(P,)`` marks the parameters the user
    held (:attr:`~pbrfit.fitting.options.Options.hold`): known, so without standard errors, and
    adding nothing to those of the values that depend on them.
    """
    names = list(PARAMETRISATIONS[model].names) + list(CAMERA_SCALES[scale].names)
    n_p = len(p)
    dof = max(n_res - len(names), 1)
    free, d, _ = _scaled(jtj)     # a zero Jacobian column: the image says nothing of it
    held = np.zeros(len(jtj), bool) if held is None else np.concatenate([held, np.zeros(len(jtj) - n_p, bool)])
    known = np.zeros(len(jtj), bool) if pinned is None else np.concatenate([pinned, np.zeros(len(jtj) - n_p, bool)])
    warnings = [("unconstrained", {"name": n}) for n, f, h in zip(names, free, known) if not f and not h]
    free &= ~known
    held &= ~known
    smoothest = bool(held[n_p - 1] and p[-1] <= PARAMETRISATIONS[model].lo[-1])
    if smoothest:           # the truth lies beyond the box: no curvature of the cost says how far
        free[n_p - 1] = False
    # every constrained parameter free (the held ones' own errors), and the held ones held (the others')
    cov_all, inv_all = _covariance(jtj, d, free, meat, bread, cost, dof)
    rest = free & ~held
    cov, inv = (cov_all, inv_all) if not (free & held).any() else _covariance(jtj, d, rest, meat, bread, cost, dof)
    corr = None
    if cov is None:
        warnings.append(("singular", {}))
    else:           # the free ones' with the held ones held, as their errors; a held one's with it free
        corr = np.full_like(jtj, np.nan)
        for keep, use in ((free, inv_all), (rest, inv)):
            if use is not None:
                dd = np.sqrt(np.diag(use))
                corr[np.ix_(keep, keep)] = use / np.outer(dd, dd)

    def se_of(fn):
        g = np.asarray(fn, np.float64)
        out = []
        for gi in g:
            if np.count_nonzero(gi) == 1 and known[:n_p][gi != 0].all() and gi[gi != 0][0] == 1:
                out.append(None)        # the value is a held parameter itself (the specular workflow's F0)
                continue
            # only the parameters a derived value depends on count (0 * nan would poison it), the known ones not;
            # a held one's as if free, where that covariance exists (else it counts as known too)
            on = (gi != 0) & ~known[:n_p]
            c = cov_all if held[:n_p][on].any() and cov_all is not None else cov
            if c is cov and held[:n_p][on].any():
                if not (on & ~held[:n_p]).any():
                    out.append(None)        # held ones' alone, and no covariance with them free
                    continue
                on &= ~held[:n_p]
            v = np.nan if c is None else gi[on] @ c[:n_p, :n_p][np.ix_(on, on)] @ gi[on]
            out.append(float(np.sqrt(max(v, 0.0))) if np.isfinite(v) else None)
        return out

    def se(i):
        c = cov_all if held[i] else cov
        if c is None or not np.isfinite(c[i, i]):
            return None
        return float(np.sqrt(max(c[i, i], 0.0)))

    rough_se = se(n_p - 1)
    d_f0, d_diffuse = d_shading
    out = {"f0": se_of(d_f0),
           "diffuse": se_of(d_diffuse),
           "roughness": rough_se,
           "alpha": None if rough_se is None else 2.0 * float(p[-1]) * rough_se}
    out["albedo"] = out["diffuse"]      # the specular workflow's albedo is its diffuse colour
    for name, idx in PARAMETRISATIONS[model].groups().items():
        out[name] = se(idx) if isinstance(idx, int) else [se(i) for i in idx]
    out.update(_camera_errors(scale, k, cov, n_p, se))
    correlations = {}
    if corr is not None:
        for i in range(len(names)):
            for j in range(i + 1, len(names)):
                c = corr[i, j]
                if np.isfinite(c) and abs(c) > CORRELATION_SHOWN:
                    correlations[f"{label(names[i])} / {label(names[j])}"] = round(float(c), 4)
    strong = []
    if corr is not None:        # a parameter held on its bound trades with none: the box holds it ...
        ses = [se(i) for i in range(len(names))]
        # ... unless the box alone holds it: as if free, its error spans its range (the images do not)
        # and its valley moves metallic or roughness, which are then the bound's choice (colours and the
        # camera's scale it moves together with, as an exposure does: the box fixes that as a convention)
        adrift = [bool(held[i] and free[i] and ses[i] is not None and ses[i] > ADRIFT_SE) for i in range(len(names))]
        moved = [bool(rest[i] and names[i] in ("metallic", "roughness")) for i in range(len(names))]
        for i in range(len(names)):
            for j in range(i + 1, len(names)):
                pair = (rest[i] and rest[j]) or (adrift[i] and moved[j]) or (adrift[j] and moved[i])
                c = corr[i, j] if pair else np.nan
                loose = max((v for v in (ses[i], ses[j]) if v is not None), default=0.0) > TRADE_OFF_SE
                if np.isfinite(c) and abs(c) > TRADE_OFF and loose:
                    strong.append((abs(c), f"{label(names[i])} / {label(names[j])}", round(float(c), 4)))
    strong.sort(reverse=True)
    if strong:
        warnings.append(("trade-off", {"pairs": [(pair, c) for _, pair, c in strong]}))
    if smoothest:
        warnings.append(("smoothest", {"roughness": float(p[-1])}))
    elif rough_se is not None and rough_se > 0.1:
        warnings.append(("rough-roughness", {"stderr": rough_se}))
    return out, correlations, warnings


def _camera_errors(scale, k, cov, n_p, se) -> dict:
    """Standard errors of the exposure (and of the white balance, green = 1) from those of
    ``log k``."""
    if scale == "exposure":
        e = se(n_p)
        return {"exposure": None if e is None else float(k[0]) * e}
    if scale != "white-balance":
        return {}
    e = se(n_p + 1)
    wb = []
    for c in range(3):
        if cov is None or c == 1:
            wb.append(None if cov is None else 0.0)
            continue
        var = cov[n_p + c, n_p + c] + cov[n_p + 1, n_p + 1] - 2 * cov[n_p + c, n_p + 1]
        wb.append(float(k[c] / k[1] * np.sqrt(max(var, 0.0))) if np.isfinite(var) else None)
    return {"exposure": None if e is None else float(k[1]) * e, "white_balance": wb}
