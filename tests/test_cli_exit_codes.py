"""The CLI's exit codes: every code documented, every failure one line on stderr and no
traceback (I/O failures, memory, internal errors, SIGTERM), and ``--dask`` values that are not
a scheduler, or a peer that accepts and never answers, refused within bounded time."""

from __future__ import annotations

import errno
import re
import socket
import threading
import time
from pathlib import Path

import pytest

import corral.cli as cli
from corral.cspace.parallel import check_dask_address, make_executor
from corral.errors import EmptyCSpaceError, GeometryError, ScenarioError

from .conftest import EXAMPLES

ROOT = Path(__file__).resolve().parents[1]


def _codes_in_doc() -> set[int]:
    table = cli.__doc__.split("====  ====", 1)[1]
    return {int(m) for m in re.findall(r"^(\d+)\s{2,}", table, flags=re.M)}


def test_every_exit_code_is_documented_in_the_cli_and_the_readme():
    codes = _codes_in_doc()
    assert {0, 1, 2, 3, 4, 5, 6, 130, 143} <= codes
    assert {cli.EXIT_IO, cli.EXIT_INTERNAL, cli.EXIT_INTERRUPTED, cli.EXIT_TERMINATED} <= codes
    readme = (ROOT / "README.md").read_text()
    section = readme[readme.index("Exit codes ("):].split("\n\n", 1)[0]
    for c in codes:
        assert re.search(rf"\b{c}\b", section), f"exit code {c} is not in the README"


def _failing(monkeypatch, exc: BaseException) -> None:
    def boom(path):
        raise exc
    monkeypatch.setattr("corral.cli.cmd_show.load", boom)


@pytest.mark.parametrize("exc, code, words", [
    (OSError(errno.ENOSPC, "No space left on device", "out/x"), 5, "No space left"),
    (PermissionError(errno.EACCES, "Permission denied", "/root/x"), 5, "Permission denied"),
    (MemoryError(), 5, "out of memory"),
    (RuntimeError("kaboom"), 6, "internal error"),
    (GeometryError("LP failed"), 6, "LP failed"),
    (EmptyCSpaceError("the C-space has no cells"), 2, "no cells"),
])
def test_failures_are_one_line_with_their_exit_code(monkeypatch, capsys, tmp_path, exc, code,
                                                    words):
    _failing(monkeypatch, exc)
    rc = cli.main(["show", str(EXAMPLES / "paper.toml"), "--out", str(tmp_path / "o")])
    err = capsys.readouterr().err
    assert rc == code
    assert words in err
    assert "Traceback" not in err and len(err.strip().splitlines()) == 1
    assert not (tmp_path / "o").exists()


def test_internal_error_traceback_only_with_verbose(monkeypatch, capsys, tmp_path):
    _failing(monkeypatch, RuntimeError("kaboom"))
    rc = cli.main(["-v", "show", str(EXAMPLES / "paper.toml"), "--out", str(tmp_path / "o")])
    assert rc == 6 and "Traceback" in capsys.readouterr().err


def test_sigterm_handler_raises_terminated_and_is_restored(monkeypatch, capsys, tmp_path):
    import signal

    before = signal.getsignal(signal.SIGTERM)

    def killed(path):
        signal.raise_signal(signal.SIGTERM)
        raise AssertionError("SIGTERM did not interrupt")  # pragma: no cover

    monkeypatch.setattr("corral.cli.cmd_show.load", killed)
    rc = cli.main(["show", str(EXAMPLES / "paper.toml"), "--out", str(tmp_path / "o")])
    assert rc == 143 and "terminated" in capsys.readouterr().err
    assert signal.getsignal(signal.SIGTERM) == before


@pytest.mark.parametrize("address", ["not a url", "tcp://host", "http://h:1", "tcp://h:99999",
                                     "tcp://h:1/path", "x" * 5000])
def test_dask_address_is_checked_before_connecting(address):
    with pytest.raises(ScenarioError, match="--dask"):
        check_dask_address(address)
    with pytest.raises(ScenarioError, match="--dask"):
        make_executor(dask=address)


def test_cli_refuses_a_dask_value_that_is_no_address(capsys, tmp_path):
    rc = cli.main(["plan", str(EXAMPLES / "doorway.toml"), "--out", str(tmp_path / "o"),
                   "--dask", "not a url", "--no-figures"])
    err = capsys.readouterr().err
    assert rc == 2 and "not a scheduler address" in err and "Traceback" not in err
    assert not (tmp_path / "o").exists()


def test_dask_peer_that_accepts_and_never_answers_times_out():
    """A TCP peer that accepts and never speaks: distributed's own timeout only covers the
    connect, and Client() then waits forever (observed > 120 s)."""
    pytest.importorskip("distributed")
    srv = socket.socket()
    srv.bind(("127.0.0.1", 0))
    srv.listen(8)
    held: list[socket.socket] = []
    stop = threading.Event()

    def accept() -> None:
        srv.settimeout(0.2)
        while not stop.is_set():
            try:
                held.append(srv.accept()[0])
            except OSError:
                pass

    th = threading.Thread(target=accept, daemon=True)
    th.start()
    try:
        ex = make_executor(dask=f"tcp://127.0.0.1:{srv.getsockname()[1]}", timeout=1.5)
        t0 = time.perf_counter()
        with pytest.raises(ScenarioError, match="did not answer|cannot reach"):
            ex.map(lambda shared, item: item, None, [1, 2])
        assert time.perf_counter() - t0 < 15
    finally:
        stop.set()
        th.join(2)
        for c in held:
            c.close()
        srv.close()


@pytest.mark.parametrize("argv, option", [
    (["plan", "--seed", "-5"], "--seed"),
    (["plan", "--coverage-samples", "1000000000000"], "--coverage-samples"),
    (["plan", "--coverage-samples", "-1"], "--coverage-samples"),
    (["run", "--frames", "0"], "--frames"),
    (["run", "--speed", "nan"], "--speed"),
    (["run", "--max-time", "inf"], "--max-time"),
    (["export", "--speed", "-1"], "--speed"),
])
def test_numeric_options_are_checked_where_they_are_read(tmp_path, capsys, argv, option):
    cmd, *rest = argv
    out = tmp_path / ("p.npz" if cmd == "export" else "o")
    with pytest.raises(SystemExit) as ei:
        cli.main([cmd, str(EXAMPLES / "doorway.toml"), "--out", str(out), *rest])
    err = capsys.readouterr().err
    assert ei.value.code == 2 and option in err and "Traceback" not in err
    assert not out.exists()


def test_outputs_get_the_umask_mode_not_the_temporary_files(tmp_path):
    """mkdtemp/mkstemp make 0700 folders and 0600 files; what corral writes must have the mode
    a plain mkdir/open gives (the user's umask), like any other tool's output."""
    import os
    import stat

    from corral.fileio import umask

    out = tmp_path / "show"
    assert cli.main(["show", str(EXAMPLES / "doorway.toml"), "--out", str(out)]) == 0
    pol = tmp_path / "p.npz"
    assert cli.main(["-q", "export", str(EXAMPLES / "doorway.toml"), "--out", str(pol),
                     "--workers", "1"]) == 0
    want_dir, want_file = 0o777 & ~umask(), 0o666 & ~umask()
    assert stat.S_IMODE(os.stat(out).st_mode) == want_dir
    for f in [*out.iterdir(), pol]:
        assert stat.S_IMODE(os.stat(f).st_mode) == want_file, f
    assert not [p for p in tmp_path.iterdir() if p.name.startswith(".")]


def _subparsers(parser) -> dict:
    import argparse

    sub = next(a for a in parser._actions if isinstance(a, argparse._SubParsersAction))
    return sub.choices


def test_the_command_table_matches_the_modules_and_the_light_parser_lists_them_all():
    """COMMANDS names exactly the cmd_* modules, with the help their register() gives, and a
    parser built for one command lists every other by name (so `corral --help` is complete)."""
    import pkgutil

    modules = sorted(m.name[4:] for m in pkgutil.iter_modules(cli.__path__)
                     if m.name.startswith("cmd_"))
    assert sorted(cli.COMMANDS) == modules
    full = cli.build_parser()
    sub = full._subparsers._group_actions[0]
    helps = {a.dest: a.help for a in sub._choices_actions}
    assert helps == cli.COMMANDS
    build = _subparsers(cli.build_parser("build"))
    assert sorted(build) == modules
    assert any(a.dest == "out" for a in build["build"]._actions)
    assert not any(a.dest == "out" for a in build["plan"]._actions)  # only listed
    assert cli.command_of(["-v", "-q", "build", "x.toml"]) == "build"
    assert cli.command_of(["--help"]) is None
    assert cli.command_of(["nope"]) is None


def _modules_after(code: str) -> set[str]:
    import subprocess
    import sys

    out = subprocess.run([sys.executable, "-c", code + "\nimport sys\n"
                          "print(' '.join(sorted(sys.modules)))"],
                         capture_output=True, text=True, check=True, cwd=ROOT).stdout
    return set(out.split())


def test_corral_help_imports_no_command_and_build_no_scipy():
    """`corral --help` imports no sub-command (nor NumPy); `corral build`'s module loads neither
    the planning jobs nor SciPy, nor does `corral plan`'s (scipy.spatial alone costs ~0.3 s at
    every start)."""
    help_mods = _modules_after("import contextlib, io\nfrom corral.cli import main\n"
                               "with contextlib.redirect_stdout(io.StringIO()):\n"
                               "    try:\n        main(['--help'])\n"
                               "    except SystemExit:\n        pass")
    assert not {m for m in help_mods if m.startswith("corral.cli.cmd_")}
    assert "numpy" not in help_mods
    alone = _modules_after("import corral.cli.cmd_build")
    assert "corral.cli.cmd_build" in alone
    assert "corral.jobs" not in alone and "corral.cli.cmd_plan" not in alone
    build_mods = _modules_after("import corral.cli.cmd_build, corral.cli.cmd_plan")
    assert not {m for m in build_mods if m.split(".")[0] == "scipy"}, sorted(
        m for m in build_mods if m.startswith("scipy"))


def test_a_small_lazy_plan_imports_no_scipy_sparse():
    """A first lazy plan of the paper example in a fresh process loads no scipy.sparse: the lazy
    search and a small graph's Dijkstra (the heap path) need none, and importing it (~0.2 s)
    was most of a fresh process's first plan."""
    mods = _modules_after("from corral.scenario import load_scenario\n"
                          "from corral.pipeline import plan_scenario\n"
                          "p = plan_scenario(load_scenario('examples/paper.toml'), lazy=True)\n"
                          "assert p.plan is not None and p.lazy is not None")
    assert "corral.planning.lazy" in mods
    assert not {m for m in mods if m.startswith("scipy.sparse")}, sorted(
        m for m in mods if m.startswith("scipy.sparse"))
