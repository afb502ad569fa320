"""The one exception type for bad input."""

from __future__ import annotations

__all__ = ["InputError", "InputWarning"]


class InputError(ValueError):
    """Bad input from the user: a file, a scene field, an option.

    The message is one line that names the problem and how to fix it. The CLI prints it
    without a traceback and exits with code 2.
    """


class InputWarning(UserWarning):
    """Input that pbrfit uses but that is likely wrong or biased (negative radiance, a lossy
    JPEG). The CLI prints it as one ``pbrfit: warning:`` line; from Python it is a warning
    that :mod:`warnings` filters can turn into an error."""
