"""The ``facemesh`` command line: one thin module per subcommand.

Each module in this package named in :data:`COMMANDS` has ``add_parser(sub)``,
which adds its subcommand to the parser; the subcommand's function calls the
library and prints.  Errors on bad input print one line,
``facemesh: error: FILE: problem``, and exit with code 2: no traceback, and no
output file left behind.
"""

from __future__ import annotations

import argparse
import importlib
import sys

from facemesh.errors import FacemeshError, MissingExtraError

EXIT_BAD_INPUT = 2
#: Exit code when the reader of stdout went away (``facemesh label ... | head``), as a shell reports SIGPIPE.
EXIT_BROKEN_PIPE = 141

#: Subcommand modules, in --help order.
COMMANDS = ("label", "demo", "template", "export", "fill", "view", "report", "batch", "live", "replay", "drive")


def build_parser() -> argparse.ArgumentParser:
    from facemesh import __version__

    p = argparse.ArgumentParser(prog="facemesh", description="Label facial optical motion capture, with no clicks.")
    p.add_argument("--version", action="version", version=f"facemesh {__version__}")
    sub = p.add_subparsers(dest="command", required=True, metavar="COMMAND")
    for name in COMMANDS:
        importlib.import_module(f"facemesh.cli.{name}").add_parser(sub)
    return p


def main(argv=None) -> int:
    parser = build_parser()
    args = parser.parse_args(argv)
    try:
        from facemesh.cli._common import check_not_input, check_sidecars_owned

        check_not_input(args)
        check_sidecars_owned(args)
        return args.func(args)
    except (FacemeshError, MissingExtraError) as exc:
        print(f"facemesh: error: {exc}", file=sys.stderr)
        return EXIT_BAD_INPUT
    except BrokenPipeError as exc:
        if _stdout_broken():
            _silence_stdout()  # the reader is gone: stop quietly, as Unix tools do, with no error line
            return EXIT_BROKEN_PIPE
        print(f"facemesh: error: {exc.strerror or exc}", file=sys.stderr)  # a socket or a child's pipe
        return EXIT_BAD_INPUT
    except OSError as exc:
        where = f"{exc.filename}: " if getattr(exc, "filename", None) else ""
        print(f"facemesh: error: {where}{exc.strerror or exc}", file=sys.stderr)
        return EXIT_BAD_INPUT
    except KeyboardInterrupt:
        print("facemesh: interrupted", file=sys.stderr)
        return 130


def _stdout_broken() -> bool:
    """Whether stdout's reader has gone (a broken pipe from anything else,
    such as a socket, is an error like any other)."""
    import select

    try:
        poller = select.poll()
        poller.register(sys.stdout.fileno(), select.POLLOUT)
        return any(ev & select.POLLERR for _, ev in poller.poll(0))  # a pipe with no reader
    except (OSError, ValueError, AttributeError):  # stdout is not a file (tests, embedding)
        return True


def _silence_stdout() -> None:
    """Point stdout at /dev/null, so that Python's flush at exit does not
    print a second BrokenPipeError (the recipe of the ``signal`` docs)."""
    import os

    try:
        devnull = os.open(os.devnull, os.O_WRONLY)
        os.dup2(devnull, sys.stdout.fileno())
    except (OSError, ValueError, AttributeError):  # stdout is not a file (tests, embedding)
        pass
