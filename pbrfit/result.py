"""What a fit returns: :class:`FitResult` or :class:`FitFailure`, their status and JSON schema.

Data only (NumPy, no JAX): a result can be read, written and compared without the solver.
How the solver stopped is a :class:`Stop` code with its own message; what a user is told
(``status``) is a :class:`Status`. The readable text of a result is :mod:`pbrfit.report`'s.
"""

from __future__ import annotations

import dataclasses
import enum
from typing import Any

import numpy as np

from .material import Material

__all__ = ["SCHEMA", "FitFailure", "FitResult", "Status", "Stop"]

#: The ``schema`` field of every result JSON (``pbrfit fit --json``, ``--jsonl`` lines).
SCHEMA = "pbrfit.result/1"


class Status(enum.StrEnum):
    """What a user is told of one fit."""

    CONVERGED = "converged"
    #: The solver converged, but the result does not explain the images (``poor_fit`` says
    #: the likely cause): see :mod:`pbrfit.fitting.diagnosis`.
    POOR_FIT = "poor fit"
    NOT_CONVERGED = "not converged"
    FAILED = "failed"


class Stop(enum.IntEnum):
    """Why the solver stopped (0: it converged), each with a one-line :attr:`message`."""

    CONVERGED = 0
    STEP_LIMIT = 1
    UNSTABLE_BOUNDS = 2
    DIVERGED = 3
    NON_FINITE = 4
    LINEAR_SOLVE = 5
    SHORT_OF_OPTIMUM = 6

    @property
    def message(self) -> str:
        return _STOP_MESSAGES[self]


#: The rounds of the active set of bounds before a still-changing set is reported. Most fits
#: take one or two; the CSE 455 grey sphere under its own lights and the linear loss takes six
#: (its first solve leaves the box on all five parameters, which are then released one or two a
#: round): at four it stopped, "not converged", at roughness 1 (held-out error 0.0635, a
#: Lambertian sphere's 0.0646), at six it converges (0.0525). A round costs a solve only where
#: the set is still changing.
ACTIVE_SET_ROUNDS = 8

_STOP_MESSAGES = {
    Stop.CONVERGED: "converged",
    Stop.STEP_LIMIT: "the solver reached its step limit (max_steps); raise it (--max-steps) or check the scene",
    Stop.UNSTABLE_BOUNDS: f"the set of parameters held on their bounds was still changing after "
                          f"{ACTIVE_SET_ROUNDS} rounds",
    Stop.DIVERGED: "the solver diverged; check the image and the scene",
    Stop.NON_FINITE: "non-finite values appeared during the solve; check the image and the scene",
    Stop.LINEAR_SOLVE: "a linear solve inside the solver failed; check the image and the scene",
    Stop.SHORT_OF_OPTIMUM: "the solver stopped short of the optimum, along a direction the images barely determine "
                           "(its own Gauss-Newton step from there is many standard errors): the parameters and their "
                           "errors are not the optimum's; fix one of the parameters that trade (e.g. a known "
                           "exposure) or add lights",
}


@dataclasses.dataclass(frozen=True)
class FitFailure:
    """An element of :func:`~pbrfit.fitting.fit_batch` that could not be fitted; ``message``
    says why (the one-line message :func:`~pbrfit.fitting.fit` would raise as an
    :class:`~pbrfit.errors.InputError`)."""

    message: str
    status: str = Status.FAILED
    converged: bool = False

    def to_dict(self) -> dict[str, Any]:
        return {"schema": SCHEMA, "status": str(Status.FAILED), "converged": False, "error": self.message}


@dataclasses.dataclass(frozen=True)
class FitResult:
    """What :func:`~pbrfit.fitting.fit` (or :func:`~pbrfit.photos.fit_dataset`) recovered, and
    how well.

    ``material`` holds the fitted parameters; ``stderr`` maps each parameter (and the derived
    ``f0``, ``diffuse`` and ``alpha``) to its standard error from the sandwich covariance
    ``(J^T J)^-1 (sum_i w_i J_i^T J_i) (J^T J)^-1``, ``w_i = (r_i / (1 - h_i))^2`` of
    the residuals ``r_i`` and their leverages ``h_i`` (0 for a noise-free image; each pixel's own
    noise counts, as a camera's grows with the signal: see
    :mod:`pbrfit.fitting.uncertainty`), or None where the images do not constrain it. Colours
    are linear RGB; ``f0_srgb`` is F0 encoded with the sRGB transfer function. ``exposure``
    (image = exposure x render: a linear factor, where a scene's ``camera.exposure`` is in
    stops) and ``white_balance`` (per channel, green = 1) are set when
    they were fitted. ``n_pixels`` counts the pixels with at least one channel fitted,
    ``n_clipped`` those with at least one channel clipped (a clipped channel is left out, the
    pixel's others fitted: a pixel may count in both); ``rms`` is over the channels fitted.
    """

    material: Material
    geometry: str
    stderr: dict[str, Any]
    rms: float
    converged: bool
    message: str
    iterations: int
    seconds: float
    n_pixels: int
    n_clipped: int
    loss: str = "linear"
    exposure: float | None = None
    white_balance: tuple[float, float, float] | None = None
    correlations: dict[str, float] = dataclasses.field(default_factory=dict)
    warnings: tuple[str, ...] = ()
    images: tuple[dict[str, Any], ...] | None = None
    holdout: dict[str, Any] | None = None
    #: Samples fitted (a dataset's pixels over all its training images), when not ``n_pixels``.
    samples: int | None = None
    #: ``--model auto``: the workflow kept, why, and each candidate's scores.
    model_choice: dict[str, Any] | None = None
    #: Where a camera scale that was not fitted with this material came from.
    scale_from: str | None = None
    #: Set when the fit does not explain its images: the likely cause, in one line (also for a
    #: fit that did not converge).
    poor_fit: str | None = None
    #: A dataset's sphere as refined by its images: centre x, y and radius in pixels.
    sphere_px: list[float] | None = None
    #: The parameters held on a bound of their box by the active set ("lower" or "upper"): the
    #: images pull them outside it (a metal's metallic = 1 is the usual case).
    on_bounds: dict[str, str] | None = None
    #: The parameters the user held at known values (``hold=``, ``--hold``), by name: not fitted.
    held: dict[str, float] | None = None
    #: The fitted residual's RMS over the images' own noise at the same samples (about 1 where
    #: the model explains all but the noise; :func:`pbrfit.fitting.diagnosis.noise_ratio`), None
    #: where not measured (a residual under half a percent). Above
    #: :data:`~pbrfit.fitting.diagnosis.MODEL_ERROR_FACTOR` the model misses something the images
    #: hold, which the standard errors (of the noise alone) do not count.
    noise_ratio: float | None = None
    #: A dataset's images left out of the fit, by file, and why (a black image).
    left_out: dict[str, str] | None = None

    @property
    def model(self) -> str:
        return self.material.model

    @property
    def identifiable(self) -> bool:
        """False when the images leave a parameter free, or let two trade off against each
        other (``warnings`` says which): the values are then one answer among many."""
        return not self.warnings

    @property
    def status(self) -> Status:
        """:attr:`Status.CONVERGED`, :attr:`Status.POOR_FIT` or :attr:`Status.NOT_CONVERGED`
        (a :class:`FitFailure` says :attr:`Status.FAILED`)."""
        if not self.converged:
            return Status.NOT_CONVERGED
        return Status.POOR_FIT if self.poor_fit else Status.CONVERGED

    @property
    def f0(self) -> tuple[float, float, float]:
        return self.material.f0

    @property
    def f0_srgb(self) -> tuple[float, float, float]:
        from .conventions import linear_to_srgb
        return tuple(float(x) for x in linear_to_srgb(self.f0))

    @property
    def alpha(self) -> float:
        return self.material.alpha

    @property
    def camera_scale(self) -> np.ndarray:
        """What the image records per channel relative to the render: exposure x white balance."""
        k = np.ones(3) * (1.0 if self.exposure is None else self.exposure)
        return k * (1.0 if self.white_balance is None else np.asarray(self.white_balance))

    def diagnosed(self, poor_fit: str | None) -> FitResult:
        """This result with its :attr:`poor_fit` cause (None: it explains its images). A
        converged poor fit's ``message`` says so and why, as its ``status`` does (it said
        "converged"); one that did not converge keeps the solver's reason."""
        if poor_fit is None:
            return dataclasses.replace(self, poor_fit=None)
        message = f"poor fit: {poor_fit}" if self.converged else self.message
        return dataclasses.replace(self, poor_fit=poor_fit, message=message)

    def to_dict(self) -> dict[str, Any]:
        """The JSON of ``pbrfit fit --json`` (schema :data:`SCHEMA`)."""
        m = self.material
        d = {
            "schema": SCHEMA,
            "model": m.model, "geometry": self.geometry, "albedo": list(m.albedo),
            "metallic": m.metallic, "roughness": m.roughness, "alpha": m.alpha,
            "f0": list(m.f0), "f0_srgb": list(self.f0_srgb), "diffuse": list(m.diffuse),
            "stderr": self.stderr, "rms": self.rms, "status": str(self.status), "converged": self.converged,
            "identifiable": self.identifiable,
            "message": self.message, "iterations": self.iterations, "seconds": self.seconds,
            "pixels": self.n_pixels, "clipped_pixels": self.n_clipped, "loss": self.loss,
            "exposure": self.exposure,
            "white_balance": None if self.white_balance is None else list(self.white_balance),
            "correlations": self.correlations, "warnings": list(self.warnings),
        }
        d["fresnel"] = m.fresnel
        for key in ("f82_tint", "eta", "k"):
            if getattr(m, key) is not None:
                d[key] = list(getattr(m, key))
        if self.images is not None:
            d["images"] = list(self.images)
        for key in ("holdout", "samples", "model_choice", "scale_from", "poor_fit", "sphere_px", "on_bounds", "held",
                    "noise_ratio", "left_out"):
            if getattr(self, key) is not None:
                d[key] = getattr(self, key)
        return d

    def summary(self) -> str:
        """A readable report: each parameter with its standard error (:mod:`pbrfit.report`)."""
        from .report import fit_summary
        return fit_summary(self)
