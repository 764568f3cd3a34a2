"""The ``hipsim`` command line.

Each subcommand lives in its own module ``experiments/cli/cmd_*.py`` exposing ``NAME``,
``HELP``, ``add_arguments(parser)`` and ``run(args) -> int``; register it in ``_COMMANDS``.
A command module imports only the standard library (and light CLI helpers) at its top and
everything heavy (JAX, ``ident``, ``ctrl``, matplotlib) inside ``run``: building the parser
imports every command module, and ``hipsim --help`` must not start JAX
(``tests/cli/test_startup.py``, ``benchmarks/bench_startup.py``). A module may define
``stdout_is_data(args) -> bool``: True when the command writes the data asked for to stdout
(JSON, TOML, a table), which ``--quiet`` then leaves alone.
"""

from __future__ import annotations

import argparse
import contextlib
import importlib
import os
import sys

from experiments.cli.version import version

_COMMANDS = [
    "experiments.cli.cmd_repro",
    "experiments.cli.cmd_generate",
    "experiments.cli.cmd_compare",
    "experiments.cli.cmd_identify",
    "experiments.cli.cmd_export",
    "experiments.cli.cmd_import_tdms",
    "experiments.cli.cmd_pipeline",
    "experiments.cli.cmd_design",
    "experiments.cli.cmd_track",
    "experiments.cli.cmd_sweep",
]

_COMPILES = {"repro", "generate", "compare", "identify", "pipeline", "design-excitation", "track",
             "sweep"}
"""Commands whose first run compiles JAX programs: a line on stderr says so before it starts."""


class CLIError(Exception):
    """A user-facing error: printed as 'hipsim: error: ...' with exit status 2."""


_QUIET_HELP = ("no progress bars and no status lines: only errors, warnings and the data a "
               "command was asked to write to stdout")


class _VersionAction(argparse.Action):
    """``--version``: looks the version up only when asked (importlib.metadata is not free)."""

    def __init__(self, option_strings, dest=argparse.SUPPRESS, default=argparse.SUPPRESS,
                 help=None):
        super().__init__(option_strings=option_strings, dest=dest, default=default, nargs=0,
                         help=help)

    def __call__(self, parser, namespace, values, option_string=None):
        print(f"hipsim {version()}")
        parser.exit()


def build_parser() -> argparse.ArgumentParser:
    """The parser of every registered command (imports the light command modules only)."""
    parser = argparse.ArgumentParser(
        prog="hipsim",
        description="Friction identification and control of the 2(3PUS+S) hip-joint simulator.",
        epilog="'hipsim COMMAND --help' describes a command. Progress bars are drawn only when "
               "stderr is a terminal.",
    )
    parser.add_argument("--version", action=_VersionAction, help="print the version and exit")
    parser.add_argument("-q", "--quiet", action="store_true", help=_QUIET_HELP)
    sub = parser.add_subparsers(dest="command", required=True, metavar="COMMAND")
    for modname in _COMMANDS:
        mod = importlib.import_module(modname)
        p = sub.add_parser(mod.NAME, help=mod.HELP, description=mod.HELP)
        mod.add_arguments(p)
        # after the command too; SUPPRESS keeps the subparser from resetting a given -q
        p.add_argument("-q", "--quiet", action="store_true", default=argparse.SUPPRESS,
                       help=_QUIET_HELP)
        p.set_defaults(_run=mod.run, _stdout_is_data=getattr(mod, "stdout_is_data", None))
    return parser


def command_names() -> list[str]:
    """The registered commands' names, in ``_COMMANDS`` order (imports the light modules)."""
    return [importlib.import_module(m).NAME for m in _COMMANDS]


def _output_options(args: argparse.Namespace) -> bool:
    """Apply ``--quiet`` and the terminal rule to ``args``; True when stdout is to be silenced.

    Progress bars (``--no-progress`` of a command) are off when stderr is not a terminal
    (a redirected log would fill with carriage returns) or with ``--quiet``.
    """
    quiet = bool(getattr(args, "quiet", False))
    if hasattr(args, "no_progress") and (quiet or not _isatty(sys.stderr)):
        args.no_progress = True
    if not quiet:
        return False
    is_data = args._stdout_is_data
    return not (is_data is not None and is_data(args))


def _isatty(stream) -> bool:
    try:
        return bool(stream.isatty())
    except (AttributeError, ValueError):
        return False


def main(argv: list[str] | None = None) -> int:
    parser = build_parser()
    args = parser.parse_args(argv)
    silence = _output_options(args)
    if (args.command in _COMPILES and not getattr(args, "quiet", False)
            and not getattr(args, "print_config", False)):
        print(f"hipsim {args.command}: starting JAX; a first run compiles its programs (up to a "
              "minute), later runs load them from the compile cache", file=sys.stderr,
              flush=True)
    from ident.core.runtime import enable_compile_cache

    enable_compile_cache()  # compiled programs are reused across runs (HIPSIM_COMPILE_CACHE)
    from ident.core.compile_profile import install

    install()  # HIPSIM_COMPILE_PROFILE=FILE: compile events as JSON lines, at exit
    return _guarded(args, silence)


def entry() -> None:
    """The ``hipsim`` console script and ``python -m experiments.cli``: :func:`main` on
    ``sys.argv``, then :func:`exit_now` with its status (``main`` itself returns, for
    callers in Python)."""
    exit_now(main())


def exit_now(code: int) -> None:
    """End the process with status ``code`` without the interpreter's teardown.

    A command's process holds a hundred-odd compiled programs, JAX's caches and the
    traced functions; freeing them object by object at exit took 0.4-0.7 s of every
    command. This does the part of the interpreter's exit that has effects and then leaves
    with ``os._exit``: it joins the other threads as the interpreter would (``threading``'s
    exit hooks: the thread pools, such as the warm-up lanes, end their work, so a compile
    in flight finishes and is written to the compile cache), runs the ``atexit`` handlers
    (the compile profile's file, logging) and flushes stdout and stderr. JAX's own handler
    is left out unless JAX runs distributed: it frees the compiled programs and the CPU
    client one by one (0.14 s), which the process's end does at once. Where this Python
    lacks either hook it exits the usual way (``sys.exit``).
    """
    import atexit
    import threading

    join_threads = getattr(threading, "_shutdown", None)
    run_handlers = getattr(atexit, "_run_exitfuncs", None)
    if join_threads is None or run_handlers is None:
        sys.exit(code)
    _flush()
    join_threads()
    _drop_jax_clean_up(atexit)
    run_handlers()
    _flush()
    os._exit(code)


def _drop_jax_clean_up(atexit) -> None:
    """Unregister JAX's exit handler (``jax._src.api.clean_up``) where JAX is loaded and not
    distributed; leave it in place wherever JAX's internals are not as expected."""
    if "jax" not in sys.modules:
        return
    try:
        from jax._src import api, distributed

        if getattr(distributed.global_state, "client", None) is None:
            atexit.unregister(api.clean_up)
    except (ImportError, AttributeError):
        pass


def _flush() -> None:
    for stream in (sys.stdout, sys.stderr):
        try:
            stream.flush()
        except (OSError, ValueError, AttributeError):  # closed, or a closed pipe
            pass


EXIT_INTERNAL = 3
"""Exit status of an unexpected exception (a bug, not bad input; 2 is bad input)."""

_USER_ERRORS = (CLIError, ValueError, FileNotFoundError, FileExistsError, PermissionError,
                IsADirectoryError, NotADirectoryError)
"""Errors about what the user gave (every ``ident.core.errors.HipsimError`` is one of these):
one line on stderr, exit status 2."""


def _guarded(args: argparse.Namespace, silence: bool) -> int:
    """Run the command; never let a traceback reach the terminal.

    Bad input (:data:`_USER_ERRORS`, which every project error subclasses) is one line
    ``hipsim CMD: error: ...`` and exit status 2. Anything else is a short message naming a
    file that holds the traceback (:func:`_crash_log`), exit status :data:`EXIT_INTERNAL`.
    """
    try:
        with _silenced_stdout(silence):
            return int(args._run(args) or 0)
    except KeyboardInterrupt:
        print(f"hipsim {args.command}: interrupted", file=sys.stderr)
        return 130
    except _USER_ERRORS as err:
        print(f"hipsim {args.command}: error: {_one_line(err)}", file=sys.stderr)
        return 2
    except Exception as err:  # the top-level guard: a bug, reported without a traceback
        where = _crash_log(args.command, err)
        print(f"hipsim {args.command}: internal error: {type(err).__name__}: "
              f"{_one_line(err)[:300]} (a bug in hipsim, not in your input; {where})",
              file=sys.stderr)
        return EXIT_INTERNAL


def _one_line(err: BaseException) -> str:
    text = str(err) or type(err).__name__
    if isinstance(err, OSError) and err.filename is not None and str(err.filename) not in text:
        text = f"{err.filename}: {text}"
    return " ".join(text.split())


def _crash_log(command: str, err: BaseException) -> str:
    """Write the traceback of ``err`` to a file; a phrase saying where (or why not)."""
    import datetime
    import tempfile
    import traceback

    folder = os.environ.get("HIPSIM_CRASH_DIR") or tempfile.gettempdir()
    stamp = datetime.datetime.now(datetime.UTC).strftime("%Y%m%dT%H%M%SZ")
    path = os.path.join(folder, f"hipsim-crash-{command}-{stamp}-{os.getpid()}.log")
    try:
        with open(path, "w", encoding="utf-8") as f:
            f.write(f"hipsim {version()}, command line: {sys.argv!r}\n\n")
            f.write("".join(traceback.format_exception(err)))
    except OSError as werr:
        return f"the traceback could not be written to {path}: {werr.strerror or werr}"
    return f"traceback written to {path}"


@contextlib.contextmanager
def _silenced_stdout(on: bool):
    if not on:
        yield
        return
    with open(os.devnull, "w", encoding="utf-8") as null, contextlib.redirect_stdout(null):
        yield


if __name__ == "__main__":  # pragma: no cover
    entry()
