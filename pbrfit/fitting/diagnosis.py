"""Does the fit explain its images? The residual against the noise the images allow, and a
likely cause when it does not.

The noise is estimated from the image alone (second differences along rows on the sphere,
robust: smooth shading cancels, pixel noise does not), so it does not depend on the model. A
fit whose relative RMS residual is above both :data:`POOR_FIT` and :data:`NOISE_FACTOR` times
that noise does not explain its images: its result says ``status: "poor fit"`` with
:func:`likely_cause`'s sentence. The thresholds leave room for honest model error (the
lecture's model on a real plastic sphere: a few percent) and catch what a wrong input does
(a wrong light convention, sRGB read as linear, a misplaced sphere: tens of percent).

:func:`f82_caveat` warns before any residual can: Hoffman's F82 curve is exact head-on and
at 82 degrees, but between 47 and 80 degrees it departs from a measured metal's by up to 0.03
(chromium, gold), which lights whose half vectors fall there trade into F0.
"""

from __future__ import annotations

import numpy as np

from ..choices import ENCODING_NAMES

__all__ = ["CLIPPED_SHARE", "DIELECTRIC_F0", "DIELECTRIC_METALLIC", "F82_DEPARTS", "F82_SHARE", "MODEL_ERROR_FACTOR",
           "MODEL_ERROR_FLOOR", "NOISE_BINS", "NOISE_FACTOR", "NOISE_IMAGES", "NOISE_TRIPLES", "OFFSET_CLOSER",
           "OUTLIER_FACTOR", "POOR_FIT", "POWER_LAW_CORRELATION", "TINT_RATIO", "clipped_caveat", "f82_caveat",
           "image_noise", "judge_fit", "likely_cause", "noise_ratio", "poor_fit", "relative", "tint_caveat",
           "weighted_squares", "workflow_hint"]

#: The relative RMS residual that a fit may always reach without being called poor.
POOR_FIT = 0.1
#: ... and the multiple of the images' own relative noise it may reach.
NOISE_FACTOR = 4.0
#: How closely ``log image`` must follow ``gamma log render`` (their correlation) for a poor
#: fit to be put down to the image's encoding: 0.993-0.999 for sRGB images read as linear
#: (plastics and gold, 8 and 16 bits, noise 0-2%), 0.951 for the CSE 455 grey sphere decoded as
#: sRGB; 0.79-0.81 for a mirror-like ball that reflects its room (the CSE 455 chrome ball,
#: simulated ones), which is light from elsewhere.
POWER_LAW_CORRELATION = 0.9
#: Half-vector angles (degrees from the view, ``acos(h.v)``) where Hoffman's F82 curve with a
#: metal's own tint departs from its exact Fresnel by 0.01-0.03 (Au, Al, Cr, Cu, Ni).
F82_DEPARTS = (47.0, 80.0)
#: ... and the share of lit samples there above which an ``f82`` fit says so (the grazing scene of
#: :func:`pbrfit.reference.grazing_scene`: 16 %, its F0 0.029 off).
F82_SHARE = 0.05
#: The share of the sphere's pixels with a clipped channel beyond which a fit says that it sees
#: their other channels only. A highlight clips a few percent; a set shot 20 times too bright
#: (8-bit, its plastic at roughness 0.3) clipped a channel of 70 %: when those pixels were left
#: out whole, its 30 % of dim pixels were explained as well by roughness 0.92 as by the true 0.3,
#: "converged", and nothing said of the clipping; with their unclipped channels fitted it finds
#: 0.3, and the brightest light is still unseen.
CLIPPED_SHARE = 0.25
#: The fitted residual's RMS over the images' own noise (:func:`noise_ratio`) beyond which a fit
#: that is not poor says that its model misses something the images hold, which its standard
#: errors (of noise alone) do not count. Photo sets of the simulator's plastic (16 lights, 96 px,
#: 16-bit): 0.94-1.03 as shot (and with noise 3 % of white); 2.0 with a 10 % vignette, 1.9 with a
#: 10 % glow of interreflection, 2.3 with a 5 % flicker of the lights, 3.5 with light directions
#: 2 degrees off, 4.6 with a black level of 2 % -- each fitted with values 9-117 of their
#: standard errors off, and "converged", nothing said.
MODEL_ERROR_FACTOR = 1.5
#: ... and the relative RMS residual below which it is not looked at (a noise-free render's is
#: float32 rounding, which no image's noise is measured against).
MODEL_ERROR_FLOOR = 0.005
#: The brightness bins of :func:`noise_ratio` (a camera's noise grows with the signal).
NOISE_BINS = 20
#: ... measured on at most this many images of a set (every k-th: a camera's noise is the same in
#: each), on about this many of their pixels (every k-th row) and samples (every k-th), so that
#: it costs a fit about a millisecond (the ratio of 256x256 renders with noise moved by 0.01).
NOISE_IMAGES, NOISE_TRIPLES = 16, 1 << 14


def clipped_caveat(n_clipped: int, n_seen: int) -> tuple[str, dict] | None:
    """The warning ``(code, details)`` of a fit where :data:`CLIPPED_SHARE` or more of its
    pixels have a clipped channel (``n_clipped`` of them, of the ``n_seen`` pixels it looked
    at, clipped or not), else None."""
    if n_seen <= 0 or n_clipped < CLIPPED_SHARE * n_seen:
        return None
    return "clipped", {"share": n_clipped / n_seen, "clipped": n_clipped}


#: A specular-workflow F0 below this in every channel is a dielectric's, and one whose largest
#: channel is above :data:`TINT_RATIO` times its smallest (by 3 standard errors) is tinted, as no
#: dielectric's is (glass, water, plastics: grey to within a few percent).
DIELECTRIC_F0, TINT_RATIO = 0.1, 1.25


def tint_caveat(f0, f0_stderr) -> tuple[str, dict] | None:
    """The warning ``(code, details)`` of a specular-workflow fit whose F0 ``(3,)`` is a
    dielectric's and tinted (:data:`DIELECTRIC_F0`, :data:`TINT_RATIO`; ``f0_stderr`` its
    standard errors, None where there are none), else None: a camera's white balance, or lights
    of colours the scene does not give, tint the images as that F0 does. The simulator's plastic
    (F0 0.04) photographed with a white balance of (1, 0.85, 1.2) and fitted under an exposure:
    the specular workflow predicted the held-out images best with F0 (0.039, 0.033, 0.047) ±
    3e-5, said nothing; fitted as a dielectric (metallic held at 0) with a white balance, its
    albedo is within 5e-4 and its white balance within 0.2 %."""
    f0 = np.asarray(f0, np.float64)
    if not f0.max() < DIELECTRIC_F0 or not f0.min() > 0:
        return None
    se = np.asarray([np.nan if e is None else e for e in (f0_stderr or [None] * 3)], np.float64)
    if f0.max() <= TINT_RATIO * f0.min() or not f0.max() - f0.min() > 3 * np.nanmax(np.append(se, 0.0)):
        return None
    return "tinted-dielectric", {"f0": f0.tolist()}


def image_noise(pixels: np.ndarray, usable: np.ndarray) -> float:
    """The noise standard deviation of an image ``(H, W, 3)`` on its ``usable`` pixels
    ``(H, W)``, from second differences along rows (``x[i-1] - 2 x[i] + x[i+1]`` has variance
    ``6 sigma^2`` under white noise and removes every linear gradient), by the median absolute
    deviation. 0 when fewer than 10 triples are usable."""
    p = np.asarray(pixels, np.float64)
    ok = usable[:, :-2] & usable[:, 1:-1] & usable[:, 2:]
    d = (p[:, :-2] - 2 * p[:, 1:-1] + p[:, 2:])[ok]
    if d.size < 30:
        return 0.0
    return float(1.4826 * np.median(np.abs(d - np.median(d))) / np.sqrt(6.0))


def noise_ratio(residual, weight, images, usables, values) -> float | None:
    """The RMS of a fit's ``residual`` ``(N, 3)`` over the RMS noise its images ``(H, W, 3)``
    hold at the same samples (``values`` ``(N, 3)``, weighted by ``weight`` squared, ``(N, 3)``
    or ``(N,)``, as the fit weighs them): about 1 where the model explains everything but the
    noise. The noise
    is measured on each image's ``usable`` pixels ``(H, W)`` from second differences along rows
    (:func:`image_noise`'s) in :data:`NOISE_BINS` bins of the pixel's own value (equal counts),
    each bin's variance by the median absolute deviation, at least the quantisation of its
    codes (the median gap between its distinct values, squared over 12): a camera's noise grows
    with the signal, and one noise for all pixels put a photo set that its model explains at 2.1
    times it, these bins at 0.94. Both are taken over the samples below the brightest tenth of
    the pixels: a highlight's second differences are its own curvature more than its noise
    (which put the noise of a shiny gold's few highlight pixels at 10-30 times what it is, or a
    tenth of it in one bin with dimmer pixels). None where the residual is below
    :data:`MODEL_ERROR_FLOOR` of the samples' RMS or the noise cannot be measured (fewer than
    3000 usable triples)."""
    every = max(1, len(values) // NOISE_TRIPLES)      # the samples, every k-th (a mean of squares: thousands do)
    x, r = (np.asarray(np.asarray(a)[::every], np.float64) for a in (values, residual))
    w2 = np.square(np.asarray(np.asarray(weight)[::every], np.float64))
    w2 = np.broadcast_to(w2 if w2.ndim == 2 else w2[:, None], x.shape)       # (per channel, or per sample)
    if not np.sum(w2 * r * r) > MODEL_ERROR_FLOOR ** 2 * np.sum(w2 * x * x):
        return None
    diffs, mids = [], []
    step = max(1, len(images) // NOISE_IMAGES)
    images, usables = images[::step], usables[::step]
    total = sum(int(np.count_nonzero(u)) for u in usables)
    for pixels, usable in zip(images, usables):
        rows, cols = np.flatnonzero(usable.any(1)), np.flatnonzero(usable.any(0))
        if not len(rows):
            continue        # every k-th row of the image's box: rows are alike, and a few thousand triples do
        box = np.s_[rows[0]:rows[-1] + 1:max(1, 3 * total // NOISE_TRIPLES), cols[0]:cols[-1] + 1]
        p, u = np.asarray(pixels[box], np.float64), usable[box]
        ok = u[:, :-2] & u[:, 1:-1] & u[:, 2:]
        diffs.append((p[:, :-2] - 2 * p[:, 1:-1] + p[:, 2:])[ok].ravel())
        mids.append(p[:, 1:-1][ok].ravel())
    if not diffs or sum(x.size for x in diffs) < 3000:
        return None
    order = np.argsort(np.concatenate(mids), kind="stable")
    mid, d = np.concatenate(mids)[order], np.concatenate(diffs)[order]
    edges = mid[np.minimum((np.linspace(0.0, 0.9, NOISE_BINS + 1) * len(mid)).astype(int), len(mid) - 1)]
    cuts = np.searchsorted(mid, edges[:-1], side="left")
    cuts = np.append(cuts, np.searchsorted(mid, edges[-1], side="right"))
    var = np.zeros(NOISE_BINS)
    for b in range(NOISE_BINS):
        db, gaps = d[cuts[b]:cuts[b + 1]], np.diff(mid[cuts[b]:cuts[b + 1]])
        if db.size:
            gap = float(np.median(gaps[gaps > 0])) if np.any(gaps > 0) else 0.0
            var[b] = max((1.4826 * np.median(np.abs(db - np.median(db)))) ** 2 / 6.0, gap * gap / 12.0)
    at = np.clip(np.searchsorted(edges, x, side="right") - 1, 0, NOISE_BINS - 1)
    bulk = (x <= edges[-1]) & (w2 > 0)
    noise = np.sum(w2[bulk] * var[at[bulk]])
    if not noise > 0:
        return None
    return float(np.sqrt(np.sum(w2[bulk] * np.square(r[bulk])) / noise))


def judge_fit(residual, target, weight, images, usables, normal, *, as_sampled=None, n_clipped: int = 0,
              encoding: str | None = None, slices=(), names=(), encodings=(),
              normal_map: bool = False) -> tuple[str | None, float | None]:
    """``(cause, noise ratio)`` of a fit's ``residual`` ``(N, 3)`` at samples ``target``
    weighed by the fit's final ``weight``: the line ``"relative RMS residual R: why"`` where
    the fit does not explain its images (above :data:`POOR_FIT` and :func:`poor_fit`'s noise of
    ``images`` on their ``usables``, pooled by the RMS of each image's :func:`image_noise`;
    :func:`likely_cause`, given the samples' ``normal``, an array or a function that makes it,
    called only then), else None; and :func:`noise_ratio`. The cause is judged on the residual
    weighed by ``as_sampled`` where given (the samples' own weights: a photo set's, whose
    robust loss sets aside the highlight pixels of wrong lights as it does specks), else by
    ``weight`` (one image under a robust loss: its specks are no poor fit). ``encodings`` and
    ``normal_map``: as :func:`likely_cause`'s."""
    ratio = noise_ratio(residual, weight, images, usables, target)
    judged = weight if as_sampled is None else as_sampled
    rel = relative(residual, target, judged)
    if rel <= POOR_FIT:             # below the floor no image's noise makes it poor: skip estimating it
        return None, ratio
    noise = float(np.sqrt(np.mean([image_noise(im.mean(-1)[..., None], on) ** 2 for im, on in zip(images, usables)])))
    if not poor_fit(rel, noise, target, judged):
        return None, ratio
    cause = likely_cause(target, residual, judged, normal() if callable(normal) else normal, n_clipped, encoding,
                         slices, names, encodings, normal_map)
    return f"relative RMS residual {rel:.3f}: {cause}", ratio


def weighted_squares(x, weight, slices=None):
    """``sum_n weight_n sum_i x_ni^2`` of samples ``x`` ``(N, C)``, or ``sum_n sum_i
    weight_ni x_ni^2`` with weights per channel ``(N, C)`` (per slice of ``slices``, as an
    array, when given), summed in float64: each sample's few squares (weighted per channel) in
    ``x``'s dtype by a matrix product, then summed (weighted) in float64 (float64 copies and
    einsum took 24 ms of 1.57 M samples, this 6)."""
    x = np.asarray(x)
    if np.ndim(weight) == 2:
        rows = (np.square(x) * np.asarray(weight).astype(x.dtype, copy=False)) @ np.ones(x.shape[1], x.dtype)
        weight = np.ones(len(rows))
    else:
        rows = np.square(x) @ np.ones(x.shape[1], x.dtype)
    w = np.asarray(weight, np.float64)
    if slices is None:
        return float(rows.astype(np.float64) @ w)
    return np.array([rows[sl].astype(np.float64) @ w[sl] for sl in slices], np.float64)


def relative(residual, target, weight) -> float:
    """The relative RMS residual ``sqrt(sum w^2 r^2 / sum w^2 t^2)`` (``weight`` ``(N,)`` or
    per channel ``(N, 3)``)."""
    w = np.square(np.asarray(weight, np.float64))
    den = weighted_squares(target, w)
    return float(np.sqrt(weighted_squares(residual, w) / den)) if den > 0 else 0.0


def _per_pixel(weight):
    """A pixel's weight where its every channel is fitted, 0 where one is not (weights ``(N,)``
    as they are)."""
    weight = np.asarray(weight)
    return weight if weight.ndim == 1 else np.where((weight > 0).all(-1), weight.max(-1), 0.0)


def poor_fit(rel_rms: float, noise: float, target, weight) -> bool:
    """Whether a relative RMS residual ``rel_rms`` is beyond what images of absolute noise
    ``noise`` (their :func:`image_noise`) allow."""
    w = np.asarray(weight) > 0
    scale = float(np.sqrt(np.mean(np.square(np.asarray(target, np.float64)[w])))) if w.any() else 0.0
    floor = noise / scale if scale > 0 else 0.0
    return rel_rms > max(POOR_FIT, NOISE_FACTOR * floor)


def likely_cause(target, residual, weight, normal, n_clipped: int = 0, encoding: str | None = None,
                 images=(), names=(), encodings=(), normal_map: bool = False) -> str:
    """One line on why a fit does not explain its images: ``target`` and ``residual``
    ``(N, 3)`` (render minus image), ``weight`` ``(N,)``, the samples' unit normals ``(N, 3)``
    (x right, y up, z towards the camera), looked at where every channel is fitted (``weight``
    ``(N,)`` or ``(N, 3)``; ``n_clipped`` the pixels with a clipped channel, of all); ``images``,
    the slices of the samples that are one
    image each (a dataset), lets the images' brightest regions be followed from one light to
    the next, and with their ``names`` the few images that alone do not fit be named
    (:func:`_outlier_images`; with each image's ``encodings``, the few read in another encoding
    than the rest are said to be so)."""
    weight = _per_pixel(weight)
    w = weight > 0
    t, r, n = np.asarray(target, np.float64)[w], np.asarray(residual, np.float64)[w], np.asarray(normal)[w]
    pred = t + r
    if n_clipped > 0.2 * (w.sum() + n_clipped):
        return (f"{n_clipped} of the sphere's pixels have a clipped channel: the highlights are lost; take the "
                "photos at a darker exposure")
    denom = float(np.sum(pred * pred))
    ratio = float(np.sum(t * pred)) / denom if denom > 0 else np.inf
    if not 0.5 < ratio < 2.0:
        how = f"{ratio:.3g} times brighter" if ratio >= 2.0 else f"{1 / ratio:.3g} times darker" if ratio > 0 else \
            "brighter"
        return (f"the image is {how} than this fit's render at its best scale: check "
                "camera.exposure (in stops, 2**exposure) and the lights' intensities, or fit the exposure "
                "(--scale exposure; scale='exposure' from Python)")
    if len(names) == len(images) >= 3:
        outliers = _outlier_images(target, residual, weight, images, names, encodings)
        if outliers:
            return outliers
    if len(images) >= 4:
        flipped = _flipped_axis(target, residual, weight, normal, images, normal_map)
        if flipped:
            return flipped
    # image ~ render^gamma, closely (log-log correlation above POWER_LAW_CORRELATION): the
    # encoding, ahead of the lopsided check (the CSE 455 grey sphere decoded as sRGB is lopsided
    # too, -0.55 left to right, as its lights come from one side). Loosely, and brighter in the
    # shadows: light the lights do not explain, once the lopsided check has not named the lights.
    power = _power_law(t, pred)
    offset = _offset(t, pred, power)
    if offset is not None:
        a, b = offset
        return (f"the image is brighter than any render by about {b:.3g} everywhere, where no light reaches too "
                f"(image ~ {a:.3g} x render + {b:.3g}, closer than any power of it): a black level the camera adds, "
                "or light from elsewhere (ambient light, the room); subtract the black level from the images, or "
                "mask out that light")
    if power is not None:
        gamma, correlation = power
        if correlation > POWER_LAW_CORRELATION and 0.3 < gamma < 0.85 and encoding != "srgb":
            return (f"the image is brighter in the shadows than any render (image ~ render^{gamma:.2f}): it looks "
                    "sRGB-encoded but was read as linear; pass --encoding srgb (encoding='srgb' from Python)")
        if correlation > POWER_LAW_CORRELATION and 1.25 < gamma < 3.5 and encoding != "linear":
            return (f"the image is darker in the shadows than any render (image ~ render^{gamma:.2f}): it looks "
                    "linear but was decoded as sRGB; pass --encoding linear (encoding='linear' from Python)")
    signed = r.sum(-1)
    for axis, name, hint in ((1, "top to bottom", "y points up"), (0, "left to right", "x points right")):
        c = np.corrcoef(signed, n[:, axis])[0, 1] if np.std(n[:, axis]) > 0 and np.std(signed) > 0 else 0.0
        if abs(c) > 0.5:
            return (f"the error is lopsided {name} (correlation {c:+.2f} with the normal): check the lights' "
                    f"directions and positions (pbrfit's {hint}, and a direction points towards the light)")
    if power is not None and power[1] <= POWER_LAW_CORRELATION and 0.3 < power[0] < 0.85:
        return (f"the image is brighter where the render is dark than these lights explain (image ~ "
                f"render^{power[0]:.2f}, loosely): light from elsewhere (a shiny sphere's reflection of the room, "
                "ambient light, a light missing from the scene); mask it out or add the light")
    radial = np.hypot(n[:, 0], n[:, 1])
    rim, core = radial > 0.85, radial < 0.7
    if rim.sum() > 20 and core.sum() > 20 and relative(r[rim], t[rim], np.ones(rim.sum())) > \
            3 * relative(r[core], t[core], np.ones(core.sum())):
        return ("the error sits at the sphere's rim: the sphere (its centre or radius) or the mask is misplaced; "
                "check them")
    return ("the fit does not explain the images: check the scene's lights (count, positions, directions), "
            "the encoding (--encoding) and the sphere's position")


#: An image of a set is an outlier when its relative RMS residual is above this many times the
#: median image's (and above :data:`POOR_FIT`): two images of twelve swapped in filenames.txt
#: fitted 0.85 and 0.78, the rest 0.013.
OUTLIER_FACTOR = 5.0


def _outlier_images(target, residual, weight, images, names, encodings=()) -> str | None:
    """The sentence naming the images of a set (at most a third of them) that alone do not fit
    (:data:`OUTLIER_FACTOR`), else None: their lights, unless they are all read in another of
    the ``encodings`` (one per image, when given; None for a float image) than the rest."""
    rel = np.array([relative(residual[sl], target[sl], weight[sl]) for sl in images])
    with np.errstate(invalid="ignore"):
        bad = np.flatnonzero((rel > OUTLIER_FACTOR * np.nanmedian(rel)) & (rel > POOR_FIT))
    if not len(bad) or len(bad) > len(images) / 3:
        return None
    shown = ", ".join(f"{names[i]} ({rel[i]:.2f})" for i in bad[:5]) + (f" and {len(bad) - 5} more" if len(bad) > 5
                                                                       else "")
    said = (f"{len(bad)} of the {len(images)} images do not fit where the rest do: {shown}, against a median "
            f"relative RMS of {np.nanmedian(rel):.3f}: ")
    theirs = {encodings[i] for i in bad} if len(encodings) == len(images) else set()
    rest = {e for i, e in enumerate(encodings) if i not in set(bad) and e is not None} if theirs else set()
    if len(theirs) == 1 and len(rest) == 1 and None not in theirs and theirs != rest:
        (other,), (usual,) = theirs, rest
        return said + (f"they are read as {ENCODING_NAMES[other]} and the rest as {ENCODING_NAMES[usual]}: their "
                       f"encoding is likely wrong; pass --encoding {usual} to read them as the rest")
    return said + ("their lights are likely wrong or swapped (check their lines in the lights file), or leave them "
                   "out")


#: A metallic-workflow fit at most this metallic is a dielectric, whose F0 that workflow fixes at 0.04.
DIELECTRIC_METALLIC = 0.1


def workflow_hint(material) -> str:
    """What a poor fit's cause adds for a metallic-workflow fit of a dielectric: its F0 is fixed
    at 0.04 there, and a glass or water (F0 0.02-0.08) is then explained by neither the lights nor
    the sphere but by the specular workflow, whose F0 is free ("" for any other fit)."""
    if material.model != "metallic" or material.metallic > DIELECTRIC_METALLIC:
        return ""
    return (f"; or, as it fits a dielectric (metallic {material.metallic:.2f}) whose F0 the metallic workflow "
            "fixes at 0.04, its F0 may be another: try --model specular (model='specular' from Python)")


def _power_law(t, pred):
    """``(gamma, correlation)`` of ``log image = gamma log render + c`` over the samples that
    both light (each channel's mean; ``t`` and ``pred`` ``(N, 3)``), or None with too few of them.
    sRGB read as linear gives gamma 0.45-0.8 (0.52 for a plastic, 0.81 for gold, whose fit bends
    its lobe towards the image), linear decoded as sRGB 1.37-2.2 (1.37-1.49 for the CSE 455 grey
    sphere, 1.47 for a simulated plastic)."""
    lit = (t.mean(-1) > 1e-3 * t.max()) & (pred.mean(-1) > 1e-3 * pred.max())
    if lit.sum() <= 50:
        return None
    x, y = np.log(pred[lit].mean(-1)), np.log(t[lit].mean(-1))
    if not (np.std(x) > 0 and np.std(y) > 0):
        return None
    return float(np.cov(x, y)[0, 1] / np.var(x, ddof=1)), float(np.corrcoef(x, y)[0, 1])


#: How much closer (sum of squares) ``image = a render + b`` must come than ``image = c
#: render^gamma`` for :func:`likely_cause` to name an offset: a black level of 5 % of white, or
#: 3 % of ambient light on the sphere (the simulator's plastic, 16 lights), 0.11 times the power
#: law's; sRGB or gamma 2.2 read as linear 3.2 and 2.9 times; the CSE 455 chrome ball (its room) 0.95.
OFFSET_CLOSER = 0.5


def _offset(t, pred, power):
    """``(a, b)`` of ``image = a render + b`` over the samples ``(N, 3)`` (each channel's mean)
    where it explains the image clearly better than the power law ``power`` (:func:`_power_law`'s
    ``(gamma, correlation)``, fitted where both light, taken as 0 where the render is) and ``b``
    is above 1 % of the image's mean, else None: a black level or ambient light, which lifts
    the pixels no light reaches too, where a wrong encoding leaves them black."""
    x, y = pred.mean(-1), t.mean(-1)
    if x.size < 50 or not np.std(x) > 0:
        return None
    a, b = np.polyfit(x, y, 1)
    if not b > 0.01 * max(float(np.mean(y)), 1e-30) or not a > 0:
        return None
    closer = float(np.sum(np.square(a * x + b - y)))
    if power is not None:
        lit = x > 0
        gamma = power[0]
        scale = np.sum(y[lit] * x[lit] ** gamma) / max(np.sum(x[lit] ** (2 * gamma)), 1e-300)
        power_sse = float(np.sum(np.square(np.where(lit, scale * np.maximum(x, 0) ** gamma, 0.0) - y)))
        if closer > OFFSET_CLOSER * power_sse:
            return None
    return float(a), float(b)


def _flipped_axis(target, residual, weight, normal, images, normal_map: bool = False) -> str | None:
    """Where each image's light-weighted centroid on the sphere (its bright side) goes, against
    where the render's goes: opposite, over the images, along an axis whose sign is wrong: the
    lights', or (``normal_map``: a surface of given normals) the normal map's."""
    t, pred = np.asarray(target, np.float64), np.asarray(target, np.float64) + np.asarray(residual, np.float64)
    w = (np.asarray(weight) > 0)[:, None]
    n = np.asarray(normal, np.float64)
    seen, shown = [], []
    for sl in images:
        a, b, ww = t[sl].mean(-1, keepdims=True) * w[sl], pred[sl].mean(-1, keepdims=True) * w[sl], n[sl]
        if a.sum() > 0 and b.sum() > 0:
            seen.append((a * ww).sum(0) / a.sum())
            shown.append((b * ww).sum(0) / b.sum())
    if len(seen) < 4:
        return None
    seen, shown = np.asarray(seen), np.asarray(shown)
    for axis, name in ((1, "y (up)"), (0, "x (right)")):
        if np.std(seen[:, axis]) > 0 and np.std(shown[:, axis]) > 0:
            c = np.corrcoef(seen[:, axis], shown[:, axis])[0, 1]
            if c < -0.5:
                which = (f"the light directions' {name[0]} or the normal map's looks flipped (a normal map's "
                         + ("green: OpenGL's y up, DirectX's y down" if axis == 1 else "red") + ")" if normal_map
                         else f"the light directions' {name[0]} looks flipped")
                return (f"from image to image the bright side of the {'surface' if normal_map else 'sphere'} moves "
                        f"opposite to the lights' {name} (correlation {c:+.2f} over {len(seen)} images): {which}; "
                        "pbrfit's x points right, y up, z towards the camera, and a direction points towards the "
                        "light")
    return None


def f82_caveat(incidence, weight) -> str | None:
    """The warning of an ``f82`` fit where more than :data:`F82_SHARE` of the lit samples (each
    sample with each light that reaches it) see half vectors in :data:`F82_DEPARTS`, else None.
    ``incidence`` is ``(M, L)`` per sample or ``(M * S^2, L)`` per supersampled ray, ``weight``
    ``(M,)`` or per channel ``(M, 3)``."""
    h_dot_v, n_dot_l = (np.asarray(x, np.float64) for x in (incidence.h_dot_v, incidence.n_dot_l))
    used = np.asarray(weight) > 0
    used = np.repeat(used if used.ndim == 1 else used.any(-1), len(n_dot_l) // len(weight))[:, None]
    lit = (n_dot_l > 0) & used & (np.asarray(incidence.radiance).max(-1) > 0)
    theta = np.degrees(np.arccos(np.clip(h_dot_v[lit], -1.0, 1.0)))
    inside = (theta > F82_DEPARTS[0]) & (theta < F82_DEPARTS[1])
    if theta.size == 0 or inside.mean() <= F82_SHARE:
        return None
    lo, hi = F82_DEPARTS
    return (f"--fresnel f82: {100 * inside.mean():.0f} % of the lit samples see their light with half vectors "
            f"{lo:.0f}-{hi:.0f} degrees from the view (median {np.median(theta[inside]):.0f}), where Hoffman's "
            "curve departs from measured metals by up to 0.03 and F0 with it; fit --fresnel conductor, or light "
            f"from near the camera and from behind the sphere (half vectors under {lo:.0f} degrees and at 82)")
