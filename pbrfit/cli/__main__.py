"""``python -m pbrfit.cli``: the ``pbrfit`` command."""

import sys

from . import main

sys.exit(main())
