"""Figures of a fit: the input, the fitted render, the signed residual and the parameters."""

from __future__ import annotations

import os

import colour
import numpy as np

from .imageio import atomic_output

__all__ = ["plot_fit", "to_display"]


def to_display(linear: np.ndarray, white: float | None = None) -> np.ndarray:
    """Linear radiance -> sRGB-encoded values in [0, 1] for display, ``white`` mapping to 1
    (default: the 99.5th percentile of the non-zero pixels)."""
    linear = np.asarray(linear, dtype=np.float64)
    if white is None:
        lit = linear[linear > 0]
        white = float(np.percentile(lit, 99.5)) if lit.size else 1.0
    return np.clip(colour.cctf_encoding(np.clip(linear / white, 0.0, 1.0), function="sRGB"), 0, 1)


def plot_fit(path: str | os.PathLike, image: np.ndarray, fitted: np.ndarray, result, *,
             truth=None, force: bool = False) -> None:
    """Write a four-panel figure: input, fit, signed residual (fit - input, mean over RGB) and
    a text panel with the parameters (and the truth, when given as a Material)."""
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    white = float(np.percentile(image[image > 0], 99.5)) if np.any(image > 0) else 1.0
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
    ext = os.path.splitext(os.fspath(path))[1] or ".png"
    with atomic_output(path, force=force) as tmp:
        fig.savefig(tmp, dpi=100, format=ext.lstrip("."))
    plt.close(fig)
