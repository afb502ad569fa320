"""``python -m pbrfit.cli``: the ``pbrfit`` command."""

from . import entry

entry()
