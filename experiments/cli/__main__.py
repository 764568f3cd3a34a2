"""``python -m experiments.cli``: the ``hipsim`` command without installing."""

from experiments.cli.app import entry

entry()
