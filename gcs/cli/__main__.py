"""``python -m gcs.cli``: the same entry point as the ``formation-gcs`` script."""

import sys

from gcs.cli import main

sys.exit(main())
