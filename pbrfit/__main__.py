"""``python -m pbrfit``: the ``pbrfit`` command, as ``python -m pbrfit.cli`` runs it (its
``--help`` imports no JAX)."""

from .cli import entry

entry()
