"""hipsim.experiments: the CLI and thin experiment entry points (sits on ident and ctrl)."""

from experiments.cli.version import __version__ as __version__
