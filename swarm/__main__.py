"""``python -m swarm``: the same as the ``swarm`` console script."""

import sys

from swarm.cli import main

sys.exit(main())
