"""Several inputs: one JSON line each, appended and flushed as each finishes, with ``--resume``.

The protocol of a ``--jsonl`` file: each line is ``{"input": PATH, "input_file": REAL PATH,
"fit_options": {...}, ...result}`` (a :class:`~pbrfit.result.FitResult`'s JSON, or ``status:
failed`` with ``error``; ``fit_options`` the options that change a result, :func:`fitted_with`); a line is
written whole and flushed to disk before the next fit starts, so an interrupted run keeps
every finished line; a torn last line (the run was killed while writing it) is dropped and
its input fitted again; ``--resume`` keeps the complete lines and fits only the inputs not in
them (inputs that failed are tried again unless ``--skip-failed``), and refuses a file whose
results were fitted with other options (a resumed file would mix them). The file is locked while a
run writes it.
"""

from __future__ import annotations

import json
import os
import sys
import time

from ..errors import InputError
from ..jsonfile import dump_json
from ..result import FitFailure, Status
from ..scene import load_scene
from .common import (
    EXIT_INPUT,
    EXIT_NOT_CONVERGED,
    EXIT_OK,
    fit_one_dataset,
    fit_options,
    input_key,
    is_dataset,
    refuse_inputs,
)

__all__ = ["LINE_START", "RESULT_OPTIONS", "Progress", "ResultLog", "fit_many", "fitted_with", "read_jsonl"]

#: The options of ``pbrfit fit`` that change a result (files among them compared as the files
#: they name): each line records them as ``fit_options``, and ``--resume`` keeps no line fitted
#: with others. (``--batch`` and ``--strict`` change no result: a batch fits each image as alone.)
RESULT_OPTIONS = ("scene", "mask", "normals", "depth", "model", "geometry", "fresnel", "encoding", "layer", "scale",
                  "loss", "hold", "supersample", "max_steps", "refine_lights", "holdout", "seed", "edge", "max_samples")
_FILE_OPTIONS = ("scene", "mask", "normals", "depth")


def fitted_with(args) -> dict:
    """The :data:`RESULT_OPTIONS` of a command line, as a line records them (None: not given)."""
    given = {name: getattr(args, name, None) for name in RESULT_OPTIONS}
    return {name: input_key(v) if name in _FILE_OPTIONS and v is not None else v for name, v in given.items()}


def _flag(name: str, value) -> str:
    """An option as the command line writes it: ``--model specular``, ``no --mask``."""
    flag = "--" + name.replace("_", "-")
    if value is None or value is False:
        return f"no {flag}"
    return flag if value is True else f"{flag} {value}"


def read_jsonl(path: str, text: str | None = None, *, keep_failed: bool = False,
               inputs=None, options: dict | None = None) -> tuple[list[str], set[str], int]:
    """The complete lines of a --jsonl file, the inputs they finished, and how many failed
    inputs are dropped to be fitted again: those among ``inputs`` (all when None; none with
    ``keep_failed``; a failed input not asked for again keeps its line). Inputs are compared as
    the files they name (:func:`input_key`), however the paths were written. A torn last line
    (the run was killed while writing it: no newline after it) is dropped; any other line that
    is not a result is refused (the file is not pbrfit's), and so is a result fitted with other
    ``options`` than these (:func:`fitted_with`; lines that do not record them are kept)."""
    if text is None:
        with open(path, encoding="utf-8") as f:
            text = f.read()
    lines = text.split("\n")
    kept, done, retried = [], set(), 0
    for i, line in enumerate(lines):
        if not line.strip():
            continue
        try:
            record = json.loads(line)
            name = record["input"]
        except (ValueError, KeyError, TypeError) as e:
            # the last line, cut short before its newline (the start of a result line that does not
            # parse): fitted again; anything else is not pbrfit's
            if i == len(lines) - 1 and isinstance(e, ValueError) and _starts_a_result(line):
                break
            raise InputError(f"{path} line {i + 1} is not a pbrfit result line; pass another --jsonl file "
                             "or --force to start it again") from None
        key = record.get("input_file") or input_key(name)     # (lines written before it was recorded)
        if record.get("status") == Status.FAILED and not keep_failed and (inputs is None or key in inputs):
            retried += 1
            continue
        fitted = record.get("fit_options")
        if options is not None and isinstance(fitted, dict) and record.get("status") != Status.FAILED:
            for name, value in options.items():
                if fitted.get(name, value) != value:
                    raise InputError(f"--resume: {path} line {i + 1} was fitted with {_flag(name, fitted[name])}, "
                                     f"this run with {_flag(name, value)}; resume with the options it was fitted "
                                     "with, or pass --force to start it again")
        done.add(key)
        kept.append(line)
    return kept, done, retried


#: How every result line starts (:meth:`ResultLog.write`).
LINE_START = '{"input": '


def _starts_a_result(line: str) -> bool:
    """Whether ``line`` starts as every result line does (or is a shorter start of one)."""
    return line.startswith(LINE_START) or LINE_START.startswith(line)


class ResultLog:
    """Where the lines go: ``path`` (created, continued with ``resume``, or replaced with
    ``force``), or standard output when ``path`` is None. ``done`` holds the inputs already in
    the file and ``retried`` the failed ones dropped from it to be fitted again (unless
    ``skip_failed``).

    The file is held under an advisory lock (``flock``) from its opening to :meth:`close`:
    a second pbrfit on the same file is refused at once, instead of appending to a file that
    the first rewrites on ``--resume``. A resumed file is rewritten in place (under the lock)
    without its torn last line and its failed inputs."""

    def __init__(self, path: str | None, *, resume: bool, force: bool, skip_failed: bool = False, inputs=None,
                 options: dict | None = None):
        import fcntl

        from ..files import atomic_output

        self.path, self.done, self.retried, self.out, self.options = path, set(), 0, sys.stdout, options
        if path is None:
            return
        exists = os.path.exists(path)
        if resume and not exists:
            raise InputError(f"--resume: {path} does not exist yet; drop --resume to start it")
        if exists and not resume and not force:
            raise InputError(f"{path} already exists; pass --resume to continue it or --force to "
                             "start it again")
        atomic_output(path, force=True)          # checks the folder; writes nothing
        f = open(path, "a+", encoding="utf-8")
        try:
            fcntl.flock(f.fileno(), fcntl.LOCK_EX | fcntl.LOCK_NB)
        except OSError:
            f.close()
            raise InputError(f"{path} is being written by another pbrfit (it holds the file's lock); wait for "
                             "it to finish, or write to another --jsonl file") from None
        kept = []
        if resume:
            f.seek(0)
            try:
                kept, self.done, self.retried = read_jsonl(path, f.read(), keep_failed=skip_failed, inputs=inputs,
                                                           options=options)
            except InputError:
                f.close()           # and its lock: the file is left as it was
                raise
        f.seek(0)
        f.truncate()
        f.write("".join(line + "\n" for line in kept))
        f.flush()
        os.fsync(f.fileno())
        self.out = f

    def write(self, path: str, record: dict) -> None:
        """One input's line (with the log's ``fit_options``), flushed to disk."""
        given = {} if self.options is None else {"fit_options": self.options}
        self.out.write(dump_json({"input": path, "input_file": input_key(path), **given, **record}) + "\n")
        self.out.flush()
        if self.out is not sys.stdout:
            os.fsync(self.out.fileno())

    def close(self) -> None:
        if self.out is not sys.stdout:
            self.out.close()         # and the lock with it


class Progress:
    """``fit 37/100  4.1 inputs/s  15 s left`` on standard error when it is a terminal."""

    def __init__(self, total: int, done: int):
        self.total, self.start_done, self.done = total, done, done
        self.t0 = time.perf_counter()
        self.live = sys.stderr.isatty()

    def update(self, n: int = 1):
        self.done += n
        if not self.live:
            return
        rate = (self.done - self.start_done) / max(time.perf_counter() - self.t0, 1e-9)
        left = (self.total - self.done) / rate if rate > 0 else float("inf")
        print(f"\r  fit {self.done}/{self.total}  {rate:.1f} inputs/s  {left:.0f} s left   ",
              end="", file=sys.stderr, flush=True)

    def say(self, line: str) -> None:
        """A line on standard error, over the progress line when there is one."""
        print(("\r\033[K" if self.live else "") + line, file=sys.stderr, flush=True)

    def close(self):
        if self.live:
            print(file=sys.stderr)


def fit_many(args, inputs) -> int:
    """Several inputs, one line each in a :class:`ResultLog`. Images sharing the scene are
    fitted in vectorised batches of ``--batch`` (:func:`pbrfit.fitting.fit_batch`), so that
    lines appear as each batch finishes; datasets one by one."""
    for name in ("json", "plot", "export"):
        if getattr(args, name) or (name == "json" and getattr(args, "json_stream", None)):
            raise InputError(f"--{name} writes one input's result; with several inputs use --jsonl FILE"
                             + (" (or --jsonl -, standard output)" if name == "json" else ""))
    if args.resume and not args.jsonl:
        raise InputError("--resume continues a --jsonl file of several inputs; pass --jsonl FILE")
    if any(not is_dataset(p) for p in inputs):   # a bad --scene/--model fails before --jsonl is created
        from ..fitting import Options
        load_scene(args.scene)
        Options(**fit_options(args, dataset=False))
    if args.jsonl:
        refuse_inputs(args, "jsonl", args.jsonl, inputs)
    log = ResultLog(args.jsonl, resume=args.resume, force=args.force, skip_failed=args.skip_failed,
                    inputs={input_key(p) for p in inputs}, options=fitted_with(args))
    todo = [p for p in inputs if input_key(p) not in log.done]
    if args.resume:
        again = f" ({log.retried} that had failed are tried again)" if log.retried else ""
        print(f"pbrfit: resuming {args.jsonl}: {len(inputs) - len(todo)} inputs already fitted, "
              f"{len(todo)} to go{again}", file=sys.stderr)
    counts = {status: 0 for status in Status}
    progress = Progress(len(inputs), len(inputs) - len(todo))

    def emit(path, record):
        status = Status(record.get("status", Status.FAILED))
        if status == Status.CONVERGED and args.strict and not record.get("identifiable", True):
            status = Status.NOT_CONVERGED
        counts[status] += 1
        log.write(path, record)
        if status == Status.FAILED:         # the summary counts failures; each one's reason is said as it fails
            progress.say(f"pbrfit: failed: {path}: {record.get('error')}")
        progress.update()

    try:
        for path in [p for p in todo if is_dataset(p)]:
            try:
                emit(path, fit_one_dataset(args, path)[1].to_dict())
            except InputError as e:
                emit(path, FitFailure(str(e)).to_dict())
        images = [p for p in todo if not is_dataset(p)]
        if images:
            _fit_images(args, images, emit)
    finally:
        progress.close()
        log.close()
    where = f" -> {args.jsonl}" if args.jsonl else ""
    print(f"pbrfit: {counts[Status.CONVERGED]} converged, {counts[Status.POOR_FIT]} poor fits, "
          f"{counts[Status.NOT_CONVERGED]} not converged, {counts[Status.FAILED]} failed, of {len(todo)} "
          f"inputs{where}", file=sys.stderr)
    if counts[Status.FAILED]:
        return EXIT_INPUT
    return EXIT_NOT_CONVERGED if counts[Status.NOT_CONVERGED] or counts[Status.POOR_FIT] else EXIT_OK


def _fit_images(args, paths, emit) -> None:
    from .. import fitting
    from ..imageio import read_image, read_mask

    scene = load_scene(args.scene)
    for first in range(0, len(paths), args.batch):
        chunk, images, masks = [], [], []
        for path in paths[first:first + args.batch]:
            try:
                image = read_image(path, encoding=args.encoding, layer=args.layer)
                masks.append(read_mask(args.mask, image.shape) if args.mask else None)
            except InputError as e:
                emit(path, FitFailure(str(e)).to_dict())
                continue
            chunk.append(path)
            images.append(image)
        if not chunk:
            continue
        results = fitting.fit_batch(images, scene, masks=masks, **fit_options(args, dataset=False))
        for path, result in zip(chunk, results):
            emit(path, result.to_dict())
