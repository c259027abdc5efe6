"""``python -m rigidseg.cli``: the ``rigidseg`` command."""
import sys

from . import main

sys.exit(main())
