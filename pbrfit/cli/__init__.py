"""The ``pbrfit`` command line: a thin layer over the Python API.

Exit codes: 0 success; 2 bad input (a one-line message, no traceback unless ``--debug``);
3 the fit ran but did not converge (its results are still printed and written, marked
``converged: false``), or with ``--strict`` is not identifiable; 130 interrupted (with several
inputs every finished line is kept); 1 an internal error (a bug: please report it with
``--debug`` output).

:mod:`~pbrfit.cli.parser` holds the arguments, :mod:`~pbrfit.cli.commands` one function per
command, :mod:`~pbrfit.cli.jsonl` the several-inputs writer with ``--resume``.
"""

from __future__ import annotations

import sys

from ..errors import InputError
from .common import EXIT_INPUT, EXIT_INTERNAL, EXIT_NOT_CONVERGED, EXIT_OK
from .parser import build_parser

__all__ = ["EXIT_INPUT", "EXIT_INTERNAL", "EXIT_NOT_CONVERGED", "EXIT_OK", "build_parser", "main"]

#: The commands that compile programs, and so switch JAX's caches on first.
_COMPILING = ("fit", "demo", "render", "calibrate-lights")


def main(argv=None) -> int:
    parser = build_parser()
    args = parser.parse_args(argv)
    if args.command is None:
        parser.print_help()
        return EXIT_INPUT
    try:
        if args.command in _COMPILING:
            from ..aot import enable_caches
            enable_caches()
        from . import commands
        return getattr(commands, args.func)(args)
    except InputError as e:
        if args.debug:
            raise
        print(f"pbrfit: error: {e}", file=sys.stderr)
        return EXIT_INPUT
    except BrokenPipeError:  # the reader went away (pbrfit table | head): not an error
        sys.stderr.close()
        return EXIT_OK
    except KeyboardInterrupt:
        print("pbrfit: interrupted", file=sys.stderr)
        return 130
    except Exception as e:  # a bug: say so in one line, the traceback is one flag away
        if args.debug:
            raise
        print(f"pbrfit: internal error: {type(e).__name__}: {e}; rerun with --debug and report it",
              file=sys.stderr)
        return EXIT_INTERNAL
