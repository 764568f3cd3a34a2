"""The ``hipsim`` command line: one ``cmd_<name>`` module per subcommand, over library calls."""

from experiments.cli.app import entry as entry
from experiments.cli.app import main as main
