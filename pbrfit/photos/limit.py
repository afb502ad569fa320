"""The best any isotropic BRDF could do: a non-parametric reflectance fitted per bin.

An isotropic BRDF that, like the lecture's, depends on the half vector only through the
half-angle ``theta_h`` (between ``n`` and ``h``) and the difference angle ``theta_d`` (between
``h`` and ``l``, equal to that between ``h`` and ``v``; Rusinkiewicz's coordinates without
``phi_d``) is a table ``rho(theta_h, theta_d)`` per channel. A pixel records
``sum over lights of rho(bin) * radiance * (n.l)`` (the camera scale is absorbed in ``rho``),
which is linear in the table: each bin's value is a least-squares fit to the training samples
that fall in it. Its held-out error is the floor for every model of that form with these
normals and lights: what pbrfit's model misses beyond it is model error.

Binning: ``theta_h`` in :data:`H_BINS` bins uniform in ``sqrt(theta_h / 90 deg)`` (fine near
the highlight, where the BRDF changes fastest), ``theta_d`` in :data:`D_BINS` uniform bins over
[0, 90] degrees. A bin no training sample reaches takes the value of the nearest bin that one
does.
"""

from __future__ import annotations

import numpy as np

__all__ = ["D_BINS", "H_BINS", "BinnedBRDF", "fit_binned"]

H_BINS = 64
D_BINS = 32


def _bins(inc) -> np.ndarray:
    """The flat bin index of every (sample, light), ``(N, L)``."""
    theta_h = np.arcsin(np.sqrt(np.clip(np.asarray(inc.sin2_h, np.float64), 0.0, 1.0)))     # not float32's n.h
    theta_d = np.arccos(np.clip(np.asarray(inc.h_dot_v, np.float64), 0.0, 1.0))
    ih = np.minimum((np.sqrt(theta_h / (np.pi / 2)) * H_BINS).astype(int), H_BINS - 1)
    jd = np.minimum((theta_d / (np.pi / 2) * D_BINS).astype(int), D_BINS - 1)
    return ih * D_BINS + jd


class BinnedBRDF:
    """A fitted table ``rho`` of shape ``(H_BINS * D_BINS, 3)``; :meth:`predict` renders it."""

    def __init__(self, rho: np.ndarray):
        self.rho = rho

    def predict(self, inc) -> np.ndarray:
        """Linear radiance ``(N, 3)`` at the samples of an incidence ``(N, L)``."""
        basis = np.asarray(inc.radiance, np.float64) * np.asarray(inc.n_dot_l, np.float64)[..., None]
        return np.sum(self.rho[_bins(inc)] * basis, axis=1)


def fit_binned(target, weight, inc) -> BinnedBRDF:
    """The least-squares table of the training samples ``target`` ``(N, 3)`` with weights
    per channel ``weight`` ``(N, 3)`` (0 = left out: a clipped channel) and incidence ``(N, L)``;
    each channel's bins that no sample of it reaches take its nearest reached bin's value."""
    from scipy import ndimage, sparse
    from scipy.sparse.linalg import lsqr

    bins = _bins(inc)
    n, n_lights = bins.shape
    basis = np.asarray(inc.radiance, np.float64) * np.asarray(inc.n_dot_l, np.float64)[..., None]   # (N, L, 3)
    w = np.asarray(weight, np.float64)
    rows = np.repeat(np.arange(n), n_lights)
    size = H_BINS * D_BINS
    rho = np.zeros((size, 3))
    for c in range(3):
        wc = w[:, c]
        values = (wc[:, None] * basis[..., c]).ravel()
        keep = values != 0
        a = sparse.csr_matrix((values[keep], (rows[keep], bins.ravel()[keep])), shape=(n, size))
        seen = np.asarray(abs(a).sum(0)).ravel() > 0
        if n_lights == 1:         # one bin per row: the normal equations are diagonal
            num = np.asarray(a.T @ (wc * np.asarray(target[:, c], np.float64))).ravel()
            den = np.asarray(a.multiply(a).sum(0)).ravel()
            rho[:, c] = np.where(den > 0, num / np.where(den > 0, den, 1.0), 0.0)
        else:
            rho[:, c] = lsqr(a, wc * np.asarray(target[:, c], np.float64), atol=1e-10, btol=1e-10)[0]
        if seen.any() and not seen.all():       # empty bins: the nearest bin with data
            grid = ~seen.reshape(H_BINS, D_BINS)
            idx = ndimage.distance_transform_edt(grid, return_distances=False, return_indices=True)
            rho[:, c] = rho[(idx[0] * D_BINS + idx[1]).ravel(), c]
    return BinnedBRDF(rho)
