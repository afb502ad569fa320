"""Reading JSON as pbrfit's scene and dataset files need it: a field given twice in one object
is refused (plain ``json`` keeps the last silently), and so are files too large or nested too
deep to be a scene or dataset (checked before parsing). And writing it as strict JSON:
:func:`dump_json` writes a number that is not finite as ``null`` (Python's ``json`` writes
``NaN``, which other parsers refuse).
"""

from __future__ import annotations

import json
import re
from typing import Any

import numpy as np

from .errors import InputError

__all__ = ["MAX_JSON_BYTES", "MAX_JSON_DEPTH", "dump_json", "load_json"]


class _Object(dict):
    """A parsed JSON object that remembers the keys it was given more than once."""

    duplicates: tuple[str, ...] = ()


def _object_pairs(pairs):
    obj = _Object(pairs)
    if len(obj) != len(pairs):
        seen = set()
        obj.duplicates = tuple(k for k, _ in pairs if k in seen or seen.add(k))
    return obj


def _first_duplicate(data, where=""):
    """The JSON path (``camera.width``, ``lights[0].intensity``) of the first field given twice."""
    if isinstance(data, dict):
        if getattr(data, "duplicates", ()):
            key = data.duplicates[0]
            return f"{where}.{key}" if where else key
        for key, value in data.items():
            found = _first_duplicate(value, f"{where}.{key}" if where else key)
            if found:
                return found
    elif isinstance(data, list):
        for i, value in enumerate(data):
            found = _first_duplicate(value, f"{where}[{i}]")
            if found:
                return found
    return None


#: The largest JSON file pbrfit reads (scenes and datasets are a few kB), and the deepest
#: nesting of arrays and objects in it (a scene needs 3 levels).
MAX_JSON_BYTES, MAX_JSON_DEPTH = 16 * 2 ** 20, 64
_JSON_STRING = re.compile(r'"(?:\\.|[^"\\])*"')


def _json_depth(text: str) -> int:
    """The deepest nesting of ``[``/``{`` in JSON text, strings left out."""
    code = np.frombuffer(_JSON_STRING.sub('""', text).encode("utf-8", "replace"), np.uint8)
    step = np.isin(code, (ord("["), ord("{"))).astype(np.int64) - np.isin(code, (ord("]"), ord("}")))
    return int(np.cumsum(step).max(initial=0))


def load_json(text: str, source: str) -> Any:
    """Parse JSON text, refusing a field given twice in one object (plain ``json`` would keep
    the last silently). Raises :class:`json.JSONDecodeError` on bad syntax and
    :class:`InputError` on a duplicate, on a text over :data:`MAX_JSON_BYTES` or nested deeper
    than :data:`MAX_JSON_DEPTH` (both checked before parsing), and on an integer too long for
    Python to read."""
    if len(text) > MAX_JSON_BYTES:
        raise InputError(f"{source} is {len(text) / 2 ** 20:.0f} MiB, more than the {MAX_JSON_BYTES // 2 ** 20} MiB "
                         "a scene or dataset file may be; pass the right file")
    depth = _json_depth(text)
    if depth > MAX_JSON_DEPTH:
        raise InputError(f"{source} nests arrays or objects {depth} deep, more than the {MAX_JSON_DEPTH} a scene or "
                         "dataset file may; pass the right file")
    try:
        data = json.loads(text, object_pairs_hook=_object_pairs)
    except ValueError as e:
        if isinstance(e, json.JSONDecodeError) or "digits" not in str(e):
            raise
        raise InputError(f"{source} holds an integer of more than 4300 digits; write numbers as numbers of "
                         "sensible size") from None
    duplicate = _first_duplicate(data)
    if duplicate:
        raise InputError(f"{source}: field {duplicate} is given twice; keep one of them")
    return data


def _finite(value):
    """``value`` with every float that is not finite as None, in lists, tuples and dicts."""
    if isinstance(value, float):
        return value if np.isfinite(value) else None
    if isinstance(value, dict):
        return {k: _finite(v) for k, v in value.items()}
    if isinstance(value, (list, tuple)):
        return [_finite(v) for v in value]
    return value


def dump_json(data: Any, **kwargs) -> str:
    """``json.dumps`` of ``data`` as strict JSON: NaN and infinities are written ``null``."""
    return json.dumps(_finite(data), allow_nan=False, **kwargs)
