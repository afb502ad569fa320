"""Figures of a fit: the input, the fitted render, the signed residual and the parameters."""

from __future__ import annotations

import dataclasses
import os

import colour
import numpy as np

from .files import atomic_output

__all__ = ["display_white", "plot_dataset_fit", "plot_fit", "plot_light_corrections", "plot_maps", "save_figure",
           "to_display"]


def save_figure(fig, path, force: bool, dpi: int = 90) -> None:
    """Write a matplotlib figure whole (its format from the extension, PNG without one) and close it."""
    import matplotlib.pyplot as plt

    ext = os.path.splitext(os.fspath(path))[1] or ".png"
    with atomic_output(path, force=force) as tmp:
        fig.savefig(tmp, dpi=dpi, format=ext.lstrip("."))
    plt.close(fig)


def display_white(linear: np.ndarray) -> float:
    """The 99.5th percentile of the non-zero pixels: the white point of :func:`to_display`."""
    lit = np.asarray(linear)[np.asarray(linear) > 0]
    return float(np.percentile(lit, 99.5)) if lit.size else 1.0


def to_display(linear: np.ndarray, white: float | None = None) -> np.ndarray:
    """Linear radiance -> sRGB-encoded values in [0, 1] for display, ``white`` mapping to 1
    (default: the 99.5th percentile of the non-zero pixels)."""
    linear = np.asarray(linear, dtype=np.float64)
    white = display_white(linear) if white is None else white
    return np.clip(colour.cctf_encoding(np.clip(linear / white, 0.0, 1.0), function="sRGB"), 0, 1)


def plot_fit(path: str | os.PathLike, image: np.ndarray, fitted: np.ndarray, result, *,
             truth=None, force: bool = False) -> None:
    """Write a four-panel figure: input, fit, signed residual (fit - input, mean over RGB) and
    a text panel with the parameters (and the truth, when given as a Material)."""
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    white = display_white(image)
    residual = (fitted - image).mean(-1)
    lim = float(np.max(np.abs(residual))) or 1.0
    fig, axes = plt.subplots(1, 4, figsize=(19, 4.2), constrained_layout=True,
                             gridspec_kw={"width_ratios": [1, 1, 1.2, 1.9]})
    axes[0].imshow(to_display(image, white))
    axes[0].set_title("input (sRGB display)")
    axes[1].imshow(to_display(fitted, white))
    axes[1].set_title(f"fit ({result.model}, {result.geometry})")
    im = axes[2].imshow(residual, cmap="RdBu_r", vmin=-lim, vmax=lim)
    axes[2].set_title("fit - input (linear, mean RGB)")
    fig.colorbar(im, ax=axes[2], shrink=0.8)
    for ax in axes[:3]:
        ax.set_xticks([])
        ax.set_yticks([])
    axes[3].axis("off")
    text = result.summary()
    if truth is not None:
        text += "\n\ntruth: F0 " + " ".join(f"{v:.3f}" for v in truth.f0) + \
            f", roughness {truth.roughness:.3f}"
    axes[3].text(0.0, 1.0, text, va="top", family="monospace", fontsize=8,
                 transform=axes[3].transAxes)
    save_figure(fig, path, force, dpi=100)


def plot_dataset_fit(path: str | os.PathLike, dataset, result, *, max_images: int = 4,
                     force: bool = False) -> None:
    """A dataset fit's figure. With held-out images: their relative RMS error image by image for
    the Lambertian sphere, the fit and the best isotropic BRDF (top), then photo / fit / signed
    residual for the worst-predicted held-out images first, one row each. The sphere is the one
    the fit used (refined by the images when the result has ``sphere_px``)."""
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from .geometry import pixel_geometry
    from .photos.sphere import sphere_scene
    from .scene import Scene
    from .shading import render

    rows_of = {im["file"]: im for im in (result.images or ())}
    held = [im for im in (result.images or ()) if im["role"] == "held out"]
    worst = {im["file"]: -im["relative_rms"] for im in held}
    order = sorted(range(len(dataset.views)), key=lambda i: worst.get(dataset.views[i].name, 1.0))
    chosen = order[:max_images]
    base = dataset.scene
    if result.sphere_px is not None:
        base = sphere_scene(base.camera.width, base.camera.height, result.sphere_px[:2], result.sphere_px[2])
    known = dict(normals=dataset.normals, depth=dataset.depth) if dataset.normals is not None else {}
    on = pixel_geometry(base).mask if not known else dataset.normals.valid
    if dataset.mask is not None:
        on = on & dataset.mask
    top = 1 if held and "limit_relative_rms" in held[0] else 0
    fig = plt.figure(figsize=(11, 3.3 * (len(chosen) + top)), constrained_layout=True)
    grid = fig.add_gridspec(len(chosen) + top, 3)
    if top:
        ax = fig.add_subplot(grid[0, :])
        x = np.arange(len(held))
        for key, label, style in (("lambertian_relative_rms", "Lambertian sphere", "s:"),
                                  ("relative_rms", f"this fit ({result.model})", "o-"),
                                  ("limit_relative_rms", "best isotropic BRDF", "^--")):
            ax.plot(x, [im[key] for im in held], style, label=label)
        ax.set_xticks(x, [os.path.basename(im["file"]) for im in held], rotation=60, fontsize=7)
        ax.set_ylabel("held-out relative RMS")
        ax.set_ylim(bottom=0)
        ax.legend(fontsize=8)
        ax.set_title("each held-out image, every usable pixel", fontsize=9)
    for k, i in enumerate(chosen):
        row = [fig.add_subplot(grid[k + top, j]) for j in range(3)]
        view = dataset.views[i]
        scene = Scene(base.camera, base.sphere, _lights_used(view, rows_of.get(view.name, {})))
        fitted = render(result.material, scene, geometry=result.geometry, **known) * result.camera_scale
        photo = np.where(on[..., None], view.image.pixels, 0.0)
        fitted = np.where(on[..., None], fitted, 0.0)
        white = display_white(photo)
        residual = np.where(view.image.clipped, np.nan, (fitted - photo).mean(-1))
        lim = float(np.nanpercentile(np.abs(residual[on]), 99)) or 1.0
        role = rows_of.get(view.name, {}).get("role", "")
        row[0].imshow(to_display(photo, white))
        row[0].set_title(f"{os.path.basename(view.name)} ({role})", fontsize=9)
        row[1].imshow(to_display(fitted, white))
        row[1].set_title("fit", fontsize=9)
        im = row[2].imshow(np.where(on, residual, np.nan), cmap="RdBu_r", vmin=-lim, vmax=lim)
        row[2].set_title("fit - photo (linear, mean RGB; clipped blank)", fontsize=9)
        fig.colorbar(im, ax=row[2], shrink=0.8)
        for ax in row:
            ax.set_xticks([])
            ax.set_yticks([])
    save_figure(fig, path, force, dpi=90)


def _lights_used(view, row):
    """The lights the fit used for ``view``: its own, or the refined one of ``row["light"]``."""
    from .scene import Light
    if "light" not in row:
        return view.lights
    old, power = view.lights[0], row["light"]["power"]
    if isinstance(power, list):         # RGB
        return (Light("directional", tuple(c * p for c, p in zip(old.color, power)),
                      direction=tuple(row["light"]["direction"]), irradiance=old.irradiance),)
    return (Light("directional", old.color, direction=tuple(row["light"]["direction"]),
                  irradiance=old.irradiance * power),)


def plot_light_corrections(path: str | os.PathLike, dataset, result, *, force: bool = False) -> None:
    """The lights a ``--refine-lights`` fit found: given and refined directions seen from the
    camera (x right, y up; the unit disc is the hemisphere towards the camera), and each
    image's correction and power factor with their standard errors."""
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    rows = [im for im in (result.images or ()) if "light" in im]
    given = {v.name: v.lights[0].direction for v in dataset.views}
    fig, (disc, corr, power) = plt.subplots(1, 3, figsize=(13, 4.2), constrained_layout=True)
    for im in rows:
        g, r = np.asarray(given[im["file"]]), np.asarray(im["light"]["direction"])
        disc.plot([g[0], r[0]], [g[1], r[1]], "-", color="k", lw=0.8)
        disc.plot(*g[:2], "o", ms=3, color="tab:grey")
        disc.plot(*r[:2], "o", ms=3, color="tab:red")
    disc.add_patch(plt.Circle((0, 0), 1.0, fill=False, lw=0.8))
    disc.set_aspect("equal")
    disc.set_xlim(-1.05, 1.05)
    disc.set_ylim(-1.05, 1.05)
    disc.set_title("light directions seen from the camera: given (grey) to refined (red)", fontsize=9)
    x = np.arange(len(rows))
    corr.errorbar(x, [im["light"]["correction_deg"] for im in rows],
                  yerr=[im["light"]["stderr"]["direction_deg"] for im in rows], fmt="o", ms=3)
    corr.set_ylabel("correction (degrees)")
    corr.set_ylim(bottom=0)
    values = np.array([np.atleast_1d(im["light"]["power"]) for im in rows])
    errors = np.array([np.atleast_1d(im["light"]["stderr"]["power"]) for im in rows])
    for c in range(values.shape[1]):
        colour_of = ("tab:blue",) if values.shape[1] == 1 else ("tab:red", "tab:green", "tab:blue")
        power.errorbar(x + 0.15 * (c - (values.shape[1] - 1) / 2), values[:, c], yerr=errors[:, c], fmt="o", ms=3,
                       color=colour_of[c])
    power.set_ylabel("power / given power")
    for ax in (corr, power):
        ax.set_xticks(x, [os.path.basename(im["file"]) for im in rows], rotation=90, fontsize=6)
        ax.set_title("each image, with its standard error", fontsize=9)
    save_figure(fig, path, force, dpi=90)


def plot_maps(path: str | os.PathLike, maps, dataset, *, n_images: int = 3, force: bool = False) -> None:
    """The maps' figure: the maps side by side (albedo or diffuse, metallic or F0, roughness,
    its standard error, the residual), then photo / render of the maps / signed residual for
    ``n_images`` of the dataset's images (spread over its lights)."""
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from .maps.fit import map_samples
    from .maps.solve import render_pixels

    chosen = np.unique(np.linspace(0, len(dataset.views) - 1, n_images).round().astype(int))
    samples = map_samples(dataclasses.replace(dataset, views=tuple(dataset.views[i] for i in chosen)),
                          maps.camera_scale)
    p = maps.values.reshape(-1, len(maps.names))[samples.index]
    pred = render_pixels(p, samples.incidence, model=maps.model, geometry=maps.geometry)
    scale = np.asarray(maps.camera_scale)[None, :, None]      # the samples are divided by it
    colour = "albedo" if maps.model == "metallic" else "diffuse"
    second = "metallic" if maps.model == "metallic" else "f0"
    panels = [(colour, maps[colour]), (second, maps[second]), ("roughness", maps["roughness"]),
              ("roughness stderr", maps["roughness_stderr"]), ("relative residual", maps.residual)]
    fig = plt.figure(figsize=(13, 2.8 * (1 + len(chosen))), constrained_layout=True)
    grid = fig.add_gridspec(1 + len(chosen), 5)
    for j, (name, img) in enumerate(panels):
        ax = fig.add_subplot(grid[0, j])
        if img.ndim == 3:
            ax.imshow(to_display(np.nan_to_num(img), 1.0))
        else:
            fig.colorbar(ax.imshow(img, cmap="magma", vmin=0, vmax=float(np.nanmax(img)) or 1.0), ax=ax, shrink=0.7)
        ax.set_title(name, fontsize=9)
    shape = maps.mask.shape
    for k, i in enumerate(chosen):
        photo = np.zeros((shape[0] * shape[1], 3))
        fitted = np.zeros_like(photo)
        photo[samples.index] = dataset.views[i].image.pixels.reshape(-1, 3)[samples.index]
        fitted[samples.index] = (pred * scale)[:, :, k]
        photo, fitted = photo.reshape(*shape, 3), fitted.reshape(*shape, 3)
        white = display_white(photo)
        residual = np.where(maps.mask, (fitted - photo).mean(-1), np.nan)
        lim = float(np.nanpercentile(np.abs(residual), 99)) or 1.0
        for j, (title, img) in enumerate(((os.path.basename(dataset.views[i].name), to_display(photo, white)),
                                          ("render of the maps", to_display(fitted, white)))):
            ax = fig.add_subplot(grid[1 + k, j])
            ax.imshow(img)
            ax.set_title(title, fontsize=9)
        ax = fig.add_subplot(grid[1 + k, 2])
        fig.colorbar(ax.imshow(residual, cmap="RdBu_r", vmin=-lim, vmax=lim), ax=ax, shrink=0.7)
        ax.set_title("render - photo (mean RGB)", fontsize=9)
    for ax in fig.axes:
        if ax.get_label() != "<colorbar>":
            ax.set_xticks([])
            ax.set_yticks([])
    save_figure(fig, path, force, dpi=80)
