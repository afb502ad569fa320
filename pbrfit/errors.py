"""The one exception type for bad input."""

from __future__ import annotations

__all__ = ["FieldError", "InputError", "InputWarning"]


class InputError(ValueError):
    """Bad input from the user: a file, a scene field, an option.

    The message is one line that names the problem and how to fix it. The CLI prints it
    without a traceback and exits with code 2.
    """


class InputWarning(UserWarning):
    """Input that pbrfit uses but that is likely wrong or biased (negative radiance, a lossy
    JPEG). The CLI prints it as one ``pbrfit: warning:`` line; from Python it is a warning
    that :mod:`warnings` filters can turn into an error."""


class FieldError(InputError):
    """An :class:`InputError` about one field of a scene's class: ``field`` (``"intensity"``,
    ``"lights[0].position"``) and ``problem`` (``"must be >= 0, got -3"``). Its message is
    ``owner + field + " " + problem``; a scene file's reader names the field where the file
    holds it (``lights[0].intensity``) instead, so that each rule is written once."""

    def __init__(self, owner: str, field: str, problem: str):
        super().__init__(f"{owner}{field} {problem}")
        self.field, self.problem = field, problem
