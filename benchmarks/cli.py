"""The ``puma560`` console script: one command, with subcommands.

Each subcommand lives in its own module, which defines ``HELP`` (one line),
``add_arguments(parser)`` and ``main(args) -> int``.  Modules keep heavy imports
(torch, stable-baselines3, ray, matplotlib) inside ``main`` so that
``puma560 --help`` stays fast.  The real work is in library functions that the
tests call directly; this file only parses arguments.
"""

from __future__ import annotations

import argparse
import importlib
import logging
import sys

#: Loggers of the project; ``-v`` / ``-q`` set their level (default INFO: the "wrote ..."
#: messages; ``-q`` warnings only, ``-qq`` errors only; ``-v`` DEBUG).
LOGGERS = ("puma560",)


def add_progress_argument(parser: argparse.ArgumentParser, *, default: bool) -> None:
    """The one spelling of the progress flag in every command: ``--progress`` / ``--no-progress``
    (``args.progress``), each command with its own default."""
    parser.add_argument("--progress", action=argparse.BooleanOptionalAction, default=default,
                        help=f"show progress bars (default: {'on' if default else 'off'})")


class _StderrHandler(logging.StreamHandler):
    """Writes to the *current* ``sys.stderr`` (which tests and notebooks replace)."""

    def __init__(self) -> None:
        super().__init__(sys.stderr)

    @property
    def stream(self):  # noqa: D102
        return sys.stderr

    @stream.setter
    def stream(self, value) -> None:
        pass


class _Formatter(logging.Formatter):
    def format(self, record: logging.LogRecord) -> str:
        msg = record.getMessage()
        return msg if record.levelno == logging.INFO else f"{record.levelname.lower()}: {msg}"


_HANDLER = _StderrHandler()
_HANDLER.setFormatter(_Formatter())


def configure_logging(verbose: int = 0, quiet: int = 0) -> int:
    """Send the project's log records to stderr at the level ``-v``/``-q`` ask for; returns it."""
    n = verbose - quiet
    level = logging.DEBUG if n >= 1 else logging.INFO if n == 0 else logging.WARNING if n == -1 else logging.ERROR
    for name in LOGGERS:
        log = logging.getLogger(name)
        log.setLevel(level)
        if _HANDLER not in log.handlers:
            log.addHandler(_HANDLER)
    return level

#: subcommand -> module
SUBCOMMANDS = {
    "reproduce": "puma560.benchmarks.reproduce",
    "paper": "puma560.benchmarks.paper",
    "run": "puma560.benchmarks.run",
    "tune": "puma560.benchmarks.tune",
    "validate": "puma560.benchmarks.validate",
    "train": "puma560.benchmarks.rl.train",
    "video": "puma560.benchmarks.video",
    "sweep": "puma560.benchmarks.sweep",
    "perf": "puma560.benchmarks.perf",
    "sensitivity": "puma560.benchmarks.sensitivity",
    "bound": "puma560.benchmarks.bound",
}


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog="puma560",
        description="PUMA 560 fault-tolerant control benchmark (AFISMC-DO paper reproduction, RL baselines, sweeps).",
    )
    verbosity = argparse.ArgumentParser(add_help=False)
    verbosity.add_argument("-v", "--verbose", action="count", default=argparse.SUPPRESS,
                           help="more log messages (DEBUG)")
    verbosity.add_argument("-q", "--quiet", action="count", default=argparse.SUPPRESS,
                           help="fewer log messages (-q: warnings only, -qq: errors only)")
    for action in verbosity._actions:
        parser._add_action(action)
    sub = parser.add_subparsers(dest="command", metavar="COMMAND", required=True)
    for name, module_name in SUBCOMMANDS.items():
        try:
            module = importlib.import_module(module_name)
        except ModuleNotFoundError as exc:
            if exc.name != module_name:
                raise
            continue  # not written yet
        p = sub.add_parser(name, help=module.HELP, description=module.HELP, parents=[verbosity])
        module.add_arguments(p)
        p.set_defaults(_main=module.main)
    return parser


def _warning_line(message, category, filename, lineno, line=None) -> str:
    """A warning as one line on stderr (``puma560: warning: ...``), without the source line."""
    return f"puma560: warning: {message}\n"


def main(argv: list[str] | None = None) -> int:
    import warnings

    warnings.formatwarning = _warning_line
    parser = build_parser()
    args = parser.parse_args(argv)
    configure_logging(getattr(args, "verbose", 0), getattr(args, "quiet", 0))
    try:
        return int(args._main(args) or 0)
    except ValueError as exc:  # bad input: a clear message, no traceback
        print(f"puma560 {args.command}: error: {exc}", file=sys.stderr)
        return 2


if __name__ == "__main__":
    sys.exit(main())
