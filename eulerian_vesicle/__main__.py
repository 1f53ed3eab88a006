"""``python -m eulerian_vesicle`` = the ``eulerian-vesicle`` command."""

import sys

from .run.cli import main

sys.exit(main())
