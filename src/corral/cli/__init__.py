"""The ``corral`` command line.

Sub-commands live in modules ``corral.cli.cmd_<name>``; each defines ``register(subparsers)``
that adds its parser and sets ``func(args) -> int``. :data:`COMMANDS` names them with their
one-line help: :func:`main` imports only the module of the command it runs (``corral --help``
imports none), since the modules between them load NumPy, shapely, HiGHS and SciPy. Errors
derived from :class:`~corral.errors.CorralError` become a one-line message on stderr and the
error's exit code; nothing is left half-written in ``--out``. Every exit code the CLI uses:

====  ===========================================================================================
code  meaning
====  ===========================================================================================
0     success
1     ``corral run`` finished without reaching the goal (``--max-time`` ran out); files written
2     bad input: a scenario, map, policy, C-space or run file, an option, an output path
      (the message names the file and the key); also argparse's usage errors
3     no path: the start's and the goal's components of the cell graph are disjoint (with the
      explanation, docs/explain.md)
4     a verification failed: ``corral check`` found a violation, ``corral certify`` an unsafe
      cell, or ``corral run``'s own exact check of its trajectory
5     the system failed the command: an I/O error (disk full, permission denied, read-only
      file system) or memory exhausted; nothing half-written is left
6     internal error: a computation failed in a way the input does not explain (a bug: please
      report it; ``-v`` prints the traceback)
130   interrupted (Ctrl-C, SIGINT)
143   terminated (SIGTERM); temporary output is removed as on any error
====  ===========================================================================================
"""

from __future__ import annotations

import argparse
import importlib
import logging
import signal
import sys
import traceback
from collections.abc import Sequence
from types import FrameType

from ..errors import CorralError

__all__ = ["main", "build_parser", "COMMANDS", "Terminated", "EXIT_IO", "EXIT_INTERNAL",
           "EXIT_INTERRUPTED", "EXIT_TERMINATED"]

EXIT_IO = 5
EXIT_INTERNAL = 6
EXIT_INTERRUPTED = 130
EXIT_TERMINATED = 128 + signal.SIGTERM


class Terminated(KeyboardInterrupt):
    """Raised in the main thread when the process receives SIGTERM, so that every ``finally``
    (temporary output folders, files being replaced) runs as it does for Ctrl-C."""


#: Every sub-command and its one-line help (as its module's ``register`` gives it; a test
#: checks that they agree), in the order ``corral --help`` lists them.
COMMANDS: dict[str, str] = {
    "build": "build the C-space and graph once; save them for --cspace",
    "certify": "prove a policy or C-space file safe for a scenario "
               "(exact geometry; exit 4 names the first unsafe cell)",
    "check": "re-verify a run folder with exact geometry",
    "export": "write the feedback policy to a portable file",
    "plan": "build the C-space and plan; write plan.json and figures",
    "run": "plan, control and simulate the abstraction",
    "show": "draw workspace, converted obstacles, districts, start, goal",
    "view": "write DIR/view.html: the plan and the run in a browser",
}


def build_parser(command: str | None = None) -> argparse.ArgumentParser:
    """The ``corral`` parser: with every sub-command's full parser (``command=None``), or with
    only ``command``'s (none for a name not in :data:`COMMANDS`, e.g. ``""``), the others listed
    by name and help alone (their modules not imported: how :func:`main` starts fast)."""
    p = argparse.ArgumentParser(
        prog="corral",
        description="Plan and verify motion of robot groups inside a shape-changing rectangle.",
        epilog="Exit codes: 0 ok, 1 run ended before the goal, 2 bad input, 3 no path, "
               "4 verification failed, 5 I/O or memory failure, 6 internal error, "
               "130 interrupted, 143 terminated.")
    p.add_argument("-v", "--verbose", action="count", default=0,
                   help="more log output (-v info, -vv debug); with -v an internal error "
                        "prints its traceback")
    p.add_argument("-q", "--quiet", action="store_true", help="no progress bars")
    sub = p.add_subparsers(dest="command", metavar="COMMAND", required=True)
    for name, help_text in COMMANDS.items():
        if command is None or name == command:
            importlib.import_module(f"{__name__}.cmd_{name}").register(sub)
        else:  # listed in `corral --help`; its module is not imported
            sub.add_parser(name, help=help_text)
    return p


def command_of(argv: Sequence[str]) -> str | None:
    """The sub-command ``argv`` names: its first word that is not an option (the top-level
    options, ``-v``/``-q``, take no value), or ``None`` when there is none or it is unknown."""
    for word in argv:
        if word == "--":
            return None
        if not word.startswith("-"):
            return word if word in COMMANDS else None
    return None


def _on_sigterm(signum: int, frame: FrameType | None) -> None:
    raise Terminated()


def main(argv: Sequence[str] | None = None) -> int:
    """Entry point; returns the exit code (see the module's table)."""
    words = sys.argv[1:] if argv is None else list(argv)
    # "" when argv names no known command (``corral --help``, a usage error): no module at all
    parser = build_parser(command_of(words) or "")
    args = parser.parse_args(words)
    level = logging.WARNING - 10 * min(args.verbose, 2)
    logging.basicConfig(level=level, format="%(levelname)s %(name)s: %(message)s")
    previous = None
    try:
        previous = signal.signal(signal.SIGTERM, _on_sigterm)
    except ValueError:  # not the main thread (an embedding program): leave SIGTERM alone
        pass
    name = f"corral {args.command}"
    try:
        return int(args.func(args) or 0)
    except CorralError as exc:
        print(f"{name}: error: {exc}", file=sys.stderr)
        if args.verbose and exc.exit_code == EXIT_INTERNAL:
            traceback.print_exc()
        return exc.exit_code
    except Terminated:
        print("corral: terminated", file=sys.stderr)
        return EXIT_TERMINATED
    except KeyboardInterrupt:
        print("corral: interrupted", file=sys.stderr)
        return EXIT_INTERRUPTED
    except OSError as exc:  # disk full, permission denied, ... where no reader named the file
        what = exc.strerror or str(exc)
        where = f": {exc.filename}" if exc.filename else ""
        print(f"{name}: error: {what}{where}", file=sys.stderr)
        return EXIT_IO
    except MemoryError:
        print(f"{name}: error: out of memory (the input asks for more than this machine has; "
              "see corral.limits)", file=sys.stderr)
        return EXIT_IO
    except Exception as exc:  # a bug: say so in one line, the traceback with -v
        print(f"{name}: internal error ({type(exc).__name__}: {exc}); please report it"
              f"{'' if args.verbose else ' (run with -v for the traceback)'}", file=sys.stderr)
        if args.verbose:
            traceback.print_exc()
        return EXIT_INTERNAL
    finally:
        if previous is not None:
            signal.signal(signal.SIGTERM, previous)


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
