"""JAX's view of pbrfit's values, asked without importing JAX: whether they are being traced
(inside ``jit``, ``grad``, ``vmap``), and the scene and the material as pytrees.

Constructors check concrete values (Python numbers, NumPy arrays) with their usual messages and
skip what cannot be checked on a tracer (or any ``jax.Array``); JAX rebuilds a pytree without
its constructor, so its checks never see the gradients or batches JAX puts in the leaves.
:func:`pbrfit.render` takes its pure-JAX path when anything is traced.

The classes are pytrees whose numeric fields are leaves (traced values welcome) and whose
fields that fix shapes and code paths are static:

=========  ========================================================  ====================
class      leaves                                                    static
=========  ========================================================  ====================
Camera     ``extent``, ``exposure``                                  ``width``, ``height``
Sphere     ``center``, ``radius``
Light      ``color``, ``position``, ``intensity``, ``direction``,    ``type``
           ``irradiance`` (None: the other type's fields)
Scene      ``camera``, ``sphere``, ``lights`` (pytrees themselves)
Material   ``albedo``, ``roughness``, ``metallic``, ``specular_f0``  ``model``
=========  ========================================================  ====================

So ``jax.grad`` of a loss of ``render(material, scene)`` gives a ``Material`` and a ``Scene``
of gradients, ``jax.vmap`` maps over a batch of them, and ``jax.jit`` compiles once per image
size, workflow and light types. Each class is registered as soon as both it and JAX are
imported: at once when JAX came first, else right after ``import jax`` (:class:`_AfterJax`),
or when pbrfit's first JAX module loads (:mod:`pbrfit.geometry`, under :func:`pbrfit.render`
and :func:`pbrfit.fit`), whichever comes first.
"""

from __future__ import annotations

import importlib.abc
import importlib.util
import sys

__all__ = ["is_traced", "register_pending", "register_when_jax"]

_PENDING: list[tuple[type, list[str], list[str]]] = []


def is_traced(*values) -> bool:
    """True when any leaf of ``values`` (nested tuples, lists, pbrfit's pytrees) is a JAX tracer."""
    jax = sys.modules.get("jax")
    if jax is None:
        return False
    return any(isinstance(leaf, jax.core.Tracer) for leaf in jax.tree_util.tree_leaves(values))


def register_when_jax(cls: type, data_fields: list[str], meta_fields: list[str]) -> type:
    """Register the dataclass ``cls`` as a JAX pytree now if JAX is imported, else as soon as
    it is (:class:`_AfterJax`) or :func:`register_pending` is called."""
    _PENDING.append((cls, data_fields, meta_fields))
    register_pending()
    if _PENDING and "jax" not in sys.modules and not any(isinstance(f, _AfterJax) for f in sys.meta_path):
        sys.meta_path.insert(0, _AfterJax())
    return cls


class _AfterJax(importlib.abc.MetaPathFinder):
    """Registers the classes waiting for JAX right after ``import jax`` runs, when pbrfit came
    first: a material or scene made before JAX was imported and handed to ``jax.grad`` is
    flattened by JAX before any pbrfit function runs (it was "not a valid JAX type"). It finds
    nothing itself: it asks the other finders for ``jax`` and wraps the loader of their spec,
    which runs JAX's own loader and hands it back to the module (``__loader__``, ``__spec__``),
    so that a probe (``importlib.util.find_spec``) leaves it waiting and resources read as ever.
    Once JAX is imported it is never asked again (Python looks in ``sys.modules`` first)."""

    _asking = False       # (while it asks the other finders: imports of one module are serialised)

    def find_spec(self, fullname, path, target=None):
        if fullname != "jax" or self._asking or not _PENDING:
            return None
        self._asking = True
        try:
            spec = importlib.util.find_spec(fullname)
        finally:
            self._asking = False
        if spec is not None and spec.loader is not None:
            spec.loader = _ThenRegister(spec.loader)
        return spec


class _ThenRegister(importlib.abc.Loader):
    def __init__(self, loader):
        self.loader = loader

    def create_module(self, spec):
        return self.loader.create_module(spec)

    def exec_module(self, module):
        module.__loader__ = module.__spec__.loader = self.loader
        self.loader.exec_module(module)
        register_pending()


def register_pending() -> None:
    """Register every class still waiting for JAX (nothing when JAX is not imported)."""
    jax = sys.modules.get("jax")
    if jax is None or not hasattr(jax, "tree_util"):
        return
    while _PENDING:
        _register(jax.tree_util, *_PENDING.pop())


def _register(tree_util, cls: type, data_fields: list[str], meta_fields: list[str]) -> None:
    """Register ``cls`` as :func:`jax.tree_util.register_dataclass` would, with its fields'
    names as keys, but rebuild it without ``__init__`` (equinox's idiom): the checks of its
    ``__post_init__`` see the values a user passes (or ``dataclasses.replace`` does), not the
    gradients, batches or placeholders JAX puts in its leaves (a Material of gradients has a
    negative roughness), and a rebuild costs no check."""
    keys = [tree_util.GetAttrKey(name) for name in data_fields]

    def flatten_with_keys(x):
        return [(k, getattr(x, k.name)) for k in keys], tuple(getattr(x, name) for name in meta_fields)

    def flatten(x):
        return [getattr(x, name) for name in data_fields], tuple(getattr(x, name) for name in meta_fields)

    def unflatten(meta, data):
        x = object.__new__(cls)
        for name, value in zip(meta_fields, meta):
            object.__setattr__(x, name, value)
        for name, value in zip(data_fields, data):
            object.__setattr__(x, name, value)
        return x

    tree_util.register_pytree_with_keys(cls, flatten_with_keys, unflatten, flatten)
