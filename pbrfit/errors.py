"""The one exception type for bad input."""

from __future__ import annotations

__all__ = ["InputError"]


class InputError(ValueError):
    """Bad input from the user: a file, a scene field, an option.

    The message is one line that names the problem and how to fix it. The CLI prints it
    without a traceback and exits with code 2.
    """
