"""The ``corral`` command line.

Sub-commands live in modules ``corral.cli.cmd_<name>``; each defines ``register(subparsers)``
that adds its parser and sets ``func(args) -> int``. Errors derived from
:class:`~corral.errors.CorralError` become a one-line message on stderr and the error's exit
code; nothing is left half-written in ``--out``. Every exit code the CLI uses:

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
import pkgutil
import signal
import sys
import traceback
from collections.abc import Sequence
from types import FrameType

from ..errors import CorralError

__all__ = ["main", "build_parser", "Terminated", "EXIT_IO", "EXIT_INTERNAL",
           "EXIT_INTERRUPTED", "EXIT_TERMINATED"]

EXIT_IO = 5
EXIT_INTERNAL = 6
EXIT_INTERRUPTED = 130
EXIT_TERMINATED = 128 + signal.SIGTERM


class Terminated(KeyboardInterrupt):
    """Raised in the main thread when the process receives SIGTERM, so that every ``finally``
    (temporary output folders, files being replaced) runs as it does for Ctrl-C."""


def build_parser() -> argparse.ArgumentParser:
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
    pkg = importlib.import_module(__name__)
    for info in sorted(pkgutil.iter_modules(pkg.__path__), key=lambda m: m.name):
        if info.name.startswith("cmd_"):
            importlib.import_module(f"{__name__}.{info.name}").register(sub)
    return p


def _on_sigterm(signum: int, frame: FrameType | None) -> None:
    raise Terminated()


def main(argv: Sequence[str] | None = None) -> int:
    """Entry point; returns the exit code (see the module's table)."""
    parser = build_parser()
    args = parser.parse_args(argv)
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
