"""``python -m edge.cli`` runs the ``watchpose`` command."""

import sys

from edge.cli import main

sys.exit(main())
