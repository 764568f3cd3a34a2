"""``python -m experiments.cli``: the ``hipsim`` command without installing."""

import sys

from experiments.cli.app import main

sys.exit(main())
