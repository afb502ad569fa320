"""The ``pbrfit`` command line: a thin layer over the Python API.

Exit codes: 0 success; 2 bad input (a one-line message, no traceback unless ``--debug``);
3 the fit ran but did not converge (its results are still printed and written, marked
``converged: false``) or is a poor fit (``status: "poor fit"``), or with ``--strict`` is not
identifiable; 130 interrupted (with several
inputs every finished line is kept); 1 an internal error (a bug: please report it with
``--debug`` output).

:mod:`~pbrfit.cli.parser` holds the arguments, :mod:`~pbrfit.cli.commands` one function per
command, :mod:`~pbrfit.cli.jsonl` the several-inputs writer with ``--resume``.
"""

from __future__ import annotations

import re
import sys
import warnings

from ..errors import InputError, InputWarning
from .common import EXIT_INPUT, EXIT_INTERNAL, EXIT_NOT_CONVERGED, EXIT_OK
from .parser import build_parser

__all__ = ["EXIT_INPUT", "EXIT_INTERNAL", "EXIT_NOT_CONVERGED", "EXIT_OK", "build_parser", "entry", "main"]

#: The commands that compile programs, and so switch JAX's caches on first.
_COMPILING = ("fit", "demo", "render", "calibrate-lights")


def entry() -> None:
    """The ``pbrfit`` command (and ``python -m pbrfit.cli``): :func:`main`, then, its output
    flushed, the process ends at once (``os._exit``): tearing down JAX's runtime and Python's
    modules took 0.13-0.15 s of a warm ``pbrfit fit`` (0.9 s in all), and the command has nothing
    left to do by then: every file it writes is closed, and renamed into place, before
    :func:`main` returns, and its background threads are joined."""
    import os
    try:
        code = main()
    except SystemExit as e:         # argparse's --help and usage errors
        code = e.code
    if not isinstance(code, int):
        if code is not None:
            print(code, file=sys.stderr)
        code = 0 if code is None else 1
    for stream in (sys.stdout, sys.stderr):
        try:
            stream.flush()
        except (OSError, ValueError):   # a reader gone (pbrfit table | head), or a stream closed
            pass
    os._exit(code)


def main(argv=None) -> int:
    parser = build_parser()
    args = parser.parse_args(_negative_values(sys.argv[1:] if argv is None else [str(a) for a in argv]))
    if args.command is None:
        parser.print_help()
        return EXIT_INPUT
    with warnings.catch_warnings():
        warnings.simplefilter("always", InputWarning)
        warnings.showwarning = _show_warning
        return _run(parser, args)


def _negative_values(argv: list[str]) -> list[str]:
    """``--linear -0.5,2,0.3`` as ``--linear=-0.5,2,0.3``: argparse takes a value that starts
    with '-' for an option unless it is one plain number, so a list of numbers is joined to its
    option here (and then refused or used by the command, with its own message)."""
    out: list[str] = []
    for arg in argv:
        if out and re.fullmatch(r"-[\d.][\d.,eE+-]*", arg) and re.fullmatch(r"--[a-z][\w-]*", out[-1]):
            out[-1] = f"{out[-1]}={arg}"
        else:
            out.append(arg)
    return out


def _show_warning(message, category, filename, lineno, file=None, line=None) -> None:
    if issubclass(category, InputWarning):
        print(f"pbrfit: warning: {message}", file=sys.stderr)
    else:
        sys.stderr.write(warnings.formatwarning(message, category, filename, lineno, line))


def _run(parser, args) -> int:
    try:
        if args.command not in _COMPILING:
            from . import commands
            return getattr(commands, args.func)(args)
        from .. import aot
        aot.enable_caches()
        aot.prefetch(args.command)      # the programs the last run ran, loaded while this one starts
        try:
            from . import commands
            return getattr(commands, args.func)(args)
        finally:
            aot.remember()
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
