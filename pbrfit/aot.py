"""Compiled programs kept between runs, so that a new ``pbrfit fit`` starts in about a second.

JAX's persistent compilation cache skips compiling, but a new process still imports the
solver's libraries, traces its Python and lowers it before it can look the machine code up.
When :func:`enable` d (the command line does, through :func:`enable_caches`), each stage of the
fit wrapped by :func:`kept` is compiled the first time it runs on a shape and its executable
saved in ``<cache>/programs`` (:mod:`jax.experimental.serialize_executable`); a later process
loads the executable: no tracing, no lowering, no compiling. A command line run also
:func:`prefetch` es: it loads, in a background thread, the programs the last run of the same
command ran, while it imports the rest of pbrfit and reads its images.

A program is keyed by its stage, its static options, the shapes and dtypes of its arguments,
JAX's and jaxlib's versions, the device, this machine's CPU features (machine code is the
CPU's) and a hash of pbrfit's own source, so that an edited or upgraded pbrfit, or a cache
folder moved to another machine, never runs a stale one. A missing, unreadable or damaged file
only costs the time to compile it again.

This module imports no other part of pbrfit.
"""

from __future__ import annotations

import concurrent.futures
import contextlib
import functools
import hashlib
import os
import tempfile
import threading

import numpy as np

__all__ = ["HOST_ALIGNMENT", "PROGRAM_SUFFIX", "QUICK_COMPILE", "cache_dir", "disable", "enable", "enable_caches",
           "enabled", "forget_loaded", "host_empty", "jit", "kept", "padded_size", "padded_rows", "prefetch",
           "quick_options", "remember"]

_DIR: str | None = None
_LOADED: dict[str, object] = {}
_AHEAD: dict[str, concurrent.futures.Future] = {}     # programs the prefetch loads, by key
_RAN: list[str] = []                                # the keys run since the prefetch, in order
_TAKEN: set[str] = set()                            # ... of which the prefetch had loaded
_PREFETCH: list = []                                # (tag, keys read, stop event, threads) of a running prefetch


#: XLA's options for the programs :func:`jit` compiles ``quick``: on a CPU, its elemental
#: emitters rather than its fusion emitters, which compile a program of many small kernels
#: faster and run it slower (jaxlib 0.10, 2-core CPU: the start's 53 kernels 0.61-0.64 -> 0.41-0.47 s
#: to compile, 2.6 -> 2.9 ms to run; the solver's compile in half the time but run 45 % slower,
#: the shading terms' run 30 % slower: both stay as they are).
QUICK_COMPILE = {"xla_cpu_use_fusion_emitters": False}


def quick_options() -> dict | None:
    """:data:`QUICK_COMPILE`, or None once an XLA has refused them ("No such compile option":
    an XLA before or after the option; its programs then compile as any other's)."""
    return dict(QUICK_COMPILE) if _QUICK_KNOWN else None


_QUICK_KNOWN = [True]


def _without_refused_options(compile_or_call):
    """``compile_or_call()``, once more after XLA refused :data:`QUICK_COMPILE` ("No such compile
    option": then they are dropped for good, and :func:`quick_options` gives None)."""
    try:
        return compile_or_call()
    except Exception as e:
        if "No such compile option" not in str(e) or not _QUICK_KNOWN:
            raise
        _QUICK_KNOWN.clear()
    return compile_or_call()


def jit(fn, *, quick=False, **kwargs):
    """``jax.jit(fn, **kwargs)``; with ``quick``, compiled with :func:`quick_options` (for a
    program whose compilation costs more than its runs save: one that runs once per fit on a
    few thousand samples). ``quick`` may also be a function of a call's arguments (those
    of the call, static ones by keyword; it is asked at each call and lowering) that says
    whether that call's program is compiled quick. The options
    reach XLA when the program compiles (a GPU's ignores the CPU's); an XLA that does not know
    them compiles it without."""
    import jax
    return _QuickJit(fn, quick, kwargs) if quick else jax.jit(fn, **kwargs)


class _QuickJit:
    """A :func:`jax.jit` function compiled with :func:`quick_options` (where its ``quick`` says
    so), made again without them if XLA refuses them."""

    def __init__(self, fn, quick, kwargs):
        self._fn, self._quick, self._kwargs = fn, quick, kwargs
        self._jitted, self._options, self._plain = None, None, None
        self._making = threading.Lock()
        functools.update_wrapper(self, fn)

    def _get(self, args, kwargs):
        import jax
        with self._making:      # (two threads would each make, and compile, a jit of their own)
            if callable(self._quick) and not self._quick(*args, **kwargs):
                if self._plain is None:
                    self._plain = jax.jit(self._fn, **self._kwargs)
                return self._plain
            if self._jitted is None or self._options != quick_options():
                self._options = quick_options()
                self._jitted = jax.jit(self._fn, compiler_options=self._options, **self._kwargs)
            return self._jitted

    def __call__(self, *args, **kwargs):
        return _without_refused_options(lambda: self._get(args, kwargs)(*args, **kwargs))

    def lower(self, *args, **kwargs):
        return self._get(args, kwargs).lower(*args, **kwargs)


def padded_size(n: int, least: int = 256) -> int:
    """The number of samples a program is compiled for when it runs on ``n``: ``n`` rounded up
    to one of eight sizes per octave (at most 12.5 % more), at least ``least``. The host pads its
    samples to it (with samples that add nothing) and cuts the outputs back, so that another
    image size, sphere or mask mostly runs programs already compiled (or kept)."""
    step = 1 << max(0, int(n).bit_length() - 4)
    return max(least, -(-int(n) // step) * step)


#: The alignment at which XLA's CPU client reads a NumPy array where it lies instead of copying
#: it into a buffer of its own (its minimum alignment, 64 bytes; NumPy's large arrays start 16
#: bytes past a page). A dense set's 19 MB of targets took 20-39 ms to copy, 0.3-0.7 ms in place.
HOST_ALIGNMENT = 64


def host_empty(shape, dtype) -> np.ndarray:
    """An uninitialised C-contiguous host array aligned to :data:`HOST_ALIGNMENT`: what the host
    builds a program's large inputs in, so that the call does not copy them. (The program then
    reads this memory: it is never written again once passed.)"""
    dtype, shape = np.dtype(dtype), tuple(int(d) for d in np.atleast_1d(shape))
    if any(d < 0 for d in shape):
        raise ValueError(f"negative dimensions are not allowed: {shape}")
    nbytes = int(np.prod(shape, dtype=np.int64)) * dtype.itemsize
    raw = np.empty(nbytes + HOST_ALIGNMENT, np.uint8)
    start = -raw.ctypes.data % HOST_ALIGNMENT
    return raw[start:start + nbytes].view(dtype).reshape(shape)


def padded_rows(x, size: int):
    """Host array ``x`` with zero rows appended to ``size`` rows (``x`` itself when it has them),
    in a :func:`host_empty` array."""
    x = np.asarray(x)
    if len(x) == size:
        return x
    out = host_empty((size,) + x.shape[1:], x.dtype)
    out[:len(x)] = x
    out[len(x):] = 0
    return out


def enable(path: str) -> None:
    """Keep programs in ``path/programs`` (created if missing)."""
    global _DIR
    folder = os.path.join(path, "programs")
    os.makedirs(folder, exist_ok=True)
    if folder != _DIR:
        forget_loaded()         # another folder: its own programs
    _DIR = folder


def enabled() -> bool:
    """Whether programs are kept and loaded (:func:`enable`)."""
    return _DIR is not None


def disable() -> None:
    """Trace and compile as usual: no program is loaded or kept."""
    global _DIR
    _DIR = None
    forget_loaded()


def forget_loaded() -> None:
    """Drop the programs loaded in this process (the next call reads them from disk again, as
    a new process would), stopping a :func:`prefetch`."""
    _stop_prefetch()
    _LOADED.clear()


def prefetch(tag: str) -> None:
    """Load, in background threads, the programs that the last process :func:`remember` ed
    under ``tag`` (a command's name) ran, in the order it ran them, so that their loading
    (XLA's executables: ~0.27 ms per KB, 0.23 s for a fit's five) overlaps what this process
    does before it needs them. :func:`remember` then writes down which this one ran, for the
    next. A program prefetched and not asked for (another image size, other options) costs only
    its loading."""
    if _DIR is None or _PREFETCH:
        return
    try:
        with open(_order_file(tag)) as f:
            keys = [k for k in f.read().split()     # a key is 40 hex digits: never a path elsewhere
                    if len(k) == 40 and set(k) <= set("0123456789abcdef")
                    and os.path.exists(os.path.join(_DIR, k + PROGRAM_SUFFIX))]
    except OSError:
        keys = []
    ahead = {k: concurrent.futures.Future() for k in keys if k not in _LOADED}
    stop = threading.Event()
    import pickle  # noqa: F401  (here, not in the thread: an import there would hold up this one's)

    from jax.experimental import serialize_executable  # noqa: F401

    def load_all(part):
        for key in part:
            ahead[key].set_result(None if stop.is_set() else _load(key))

    # the largest (the solver's, half of the bytes) in a thread of its own, the rest in order in
    # another: a warm fit's main() 0.248 -> 0.231 s (medians of eight interleaved pairs)
    largest = max(ahead, key=_file_size, default=None)
    parts = [part for part in ([largest] if ahead else [], [k for k in ahead if k != largest]) if part]
    threads = [threading.Thread(target=load_all, args=(part,), name="pbrfit-prefetch", daemon=True) for part in parts]
    _AHEAD.update(ahead)
    _RAN.clear()
    _TAKEN.clear()
    _PREFETCH.append((tag, keys, stop, threads))
    for thread in threads:
        thread.start()


def remember() -> int:
    """End a :func:`prefetch`: write down, for the next of the same tag, the programs this
    process ran since (nothing when they are those it prefetched, or none ran). Returns how
    many of them the prefetch had loaded."""
    if not _PREFETCH:
        return 0
    tag, keys, _, _ = _PREFETCH[0]
    ran = list(_RAN)
    _stop_prefetch()
    if _DIR is not None and ran and ran != keys:
        _write_whole(_order_file(tag), lambda: "\n".join(ran).encode() + b"\n")
    return len(_TAKEN)


def _file_size(key: str) -> int:
    try:
        return os.path.getsize(os.path.join(_DIR, key + PROGRAM_SUFFIX))
    except OSError:             # gone meanwhile: its load finds out
        return 0


def _order_file(tag: str) -> str:
    return os.path.join(_DIR, f"{tag}.order")


def _stop_prefetch() -> None:
    """Stop a running :func:`prefetch` (after the program it is loading: a thread still inside
    XLA when the interpreter exits could meet a half torn-down runtime)."""
    if _PREFETCH:
        _, _, stop, threads = _PREFETCH.pop()
        stop.set()
        for thread in threads:
            thread.join()
    _AHEAD.clear()


def cache_dir() -> str | None:
    """Where compiled programs are kept between runs: ``$PBRFIT_CACHE_DIR``, else the user's
    cache folder (``$XDG_CACHE_HOME/pbrfit/jax`` or ``~/.cache/pbrfit/jax``); None when
    ``PBRFIT_CACHE_DIR`` is ``off``."""
    path = os.environ.get("PBRFIT_CACHE_DIR")
    if path is not None:
        return None if path.strip().lower() in ("", "off", "0", "none") else path
    base = os.environ.get("XDG_CACHE_HOME") or os.path.join(os.path.expanduser("~"), ".cache")
    return os.path.join(base, "pbrfit", "jax")


def enable_caches() -> None:
    """Switch on JAX's persistent compilation cache and the kept programs in :func:`cache_dir`,
    so that a repeated ``pbrfit fit`` neither traces nor compiles what it ran once. An
    unwritable cache folder only costs time: the caches then stay off."""
    path = cache_dir()
    if path is None:
        return
    try:
        os.makedirs(path, exist_ok=True)
    except OSError:
        return
    import jax
    jax.config.update("jax_compilation_cache_dir", path)
    jax.config.update("jax_persistent_cache_min_compile_time_secs", 0.0)
    jax.config.update("jax_persistent_cache_min_entry_size_bytes", 0)
    try:
        enable(path)
    except OSError:
        pass


def _initialise_lapack() -> None:
    """Register JAX's LAPACK kernels, as loading a ``jax.export`` module does (it imports SciPy's
    BLAS: 0.13 s), for a kept executable that calls them; none of the fit's does."""
    from jax._src.lax import linalg
    linalg.initialize_lapack()


#: A kept program's file: XLA's compiled executable (machine code for this machine's CPU or GPU).
PROGRAM_SUFFIX = ".xla"


@functools.cache
def _machine() -> str:
    """What compiled code depends on beyond JAX: jaxlib, the device and the CPU's features."""
    import platform

    import jax
    import jaxlib
    flags = ""
    try:
        with open("/proc/cpuinfo") as f:
            flags = next((line for line in f if line.startswith(("flags", "Features"))), "")
    except OSError:
        pass
    return repr((jaxlib.__version__, jax.devices()[0].device_kind, platform.machine(), platform.processor(), flags))


@functools.cache
def _source_hash() -> str:
    h = hashlib.sha256()
    root = os.path.dirname(os.path.abspath(__file__))
    for folder, dirs, files in sorted(os.walk(root)):
        dirs.sort()
        for name in sorted(files):
            if name.endswith(".py"):
                path = os.path.join(folder, name)
                with open(path, "rb") as f:
                    h.update(os.path.relpath(path, root).encode() + f.read())
    return h.hexdigest()


def kept(jitted, name: str):
    """``jitted`` (a :func:`jax.jit` function whose static arguments are passed by keyword),
    run from its kept program, saved under ``name``, when :func:`enable` d."""

    @functools.wraps(jitted)
    def call(*args, **static):
        if _DIR is None:
            return jitted(*args, **static)
        import jax
        leaves, tree = jax.tree_util.tree_flatten(args)
        if any(isinstance(x, jax.core.Tracer) for x in leaves):
            return jitted(*args, **static)      # called inside a traced function
        if any(isinstance(x, jax.Array) and len(x.sharding.device_set) > 1 for x in leaves):
            return jitted(*args, **static)      # sharded over devices: traced for them
        signature = [(np.shape(x), np.dtype(getattr(x, "dtype", type(x))).name) for x in leaves]
        key = hashlib.sha256(repr((name, sorted(static.items()), str(tree), signature, jax.__version__,
                                   jax.default_backend(), jax.config.jax_enable_x64, _source_hash(), _machine())
                                  ).encode()).hexdigest()[:40]
        fn = _LOADED.get(key)
        if fn is None:
            ahead = _AHEAD.pop(key, None)
            fn = ahead.result() if ahead is not None else None
            if fn is not None:
                _TAKEN.add(key)
            else:
                fn = _load(key)
            if fn is None:
                fn = _compile(key, jitted, args, static)
            _LOADED[key] = fn
            _RAN.append(key)
        return fn(*args)

    return call


_COMPILING = threading.Lock()


@contextlib.contextmanager
def _without_persistent_cache():
    """XLA's own compilation, not JAX's persistent cache: an executable read from that cache
    and serialised again lacks some of its functions (jaxlib 0.10 on CPU: "Function ... not
    found" when the kept copy runs), which every new pbrfit (a new key, the cache still full)
    would meet. Other compilations meanwhile only miss the cache."""
    import jax
    from jax.experimental.compilation_cache import compilation_cache

    was = jax.config.jax_enable_compilation_cache
    jax.config.update("jax_enable_compilation_cache", False)
    compilation_cache.reset_cache()
    try:
        yield
    finally:
        jax.config.update("jax_enable_compilation_cache", was)
        compilation_cache.reset_cache()


def _load(key):
    """The compiled program of ``key`` read from its file (XLA's executable, serialised); None
    when it is missing or damaged."""
    import pickle

    from jax.experimental import serialize_executable
    try:
        with open(os.path.join(_DIR, key + PROGRAM_SUFFIX), "rb") as f:
            blob, in_tree, out_tree, lapack = pickle.load(f)
        if lapack:
            _initialise_lapack()
        return serialize_executable.deserialize_and_load(blob, in_tree, out_tree)
    except Exception:           # missing or damaged: compiled again
        return None


def _compile(key, jitted, args, static):
    """The program of ``key`` compiled now, and written to its file."""
    import pickle

    from jax.experimental import serialize_executable
    with _COMPILING, _without_persistent_cache():
        compiled = _without_refused_options(lambda: jitted.lower(*args, **static).compile())
    _write_whole(os.path.join(_DIR, key + PROGRAM_SUFFIX), lambda: pickle.dumps(
        (*serialize_executable.serialize(compiled), "lapack" in compiled.as_text())))
    return compiled


def _write_whole(path: str, content) -> None:
    """The bytes ``content()`` written to ``path`` atomically: a concurrent reader sees all of
    them or none. An unwritable cache (or a program that cannot be serialised) only costs time."""
    import pickle

    tmp = None
    try:
        blob = content()
        fd, tmp = tempfile.mkstemp(dir=_DIR, suffix=".tmp")
        with os.fdopen(fd, "wb") as f:
            f.write(blob)
        os.replace(tmp, path)
    except (OSError, pickle.PicklingError, TypeError, ValueError):
        if tmp is not None and os.path.exists(tmp):
            os.unlink(tmp)
