"""The ``hipsim`` command line: one ``cmd_<name>`` module per subcommand, over library calls."""

from experiments.cli.main import main as main
