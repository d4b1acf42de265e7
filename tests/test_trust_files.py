"""Hostile and failing files (issue 14, parts 2 and 5): decompression bombs and huge declared
shapes are refused before anything is decompressed (memory-bounded in a subprocess), JSON
policies by size and nesting; the C-space digest covers meta and old formats are refused;
every policy header field is under the checksum; a failing write (disk full, permission
denied, a folder in the way) is a typed error with nothing half-written and the old file
intact; bad query states are ControlErrors, never IndexError/ValueError tracebacks."""

from __future__ import annotations

import errno
import io
import json
import os
import subprocess
import sys
import textwrap
import zipfile
import zlib
from pathlib import Path

import numpy as np
import pytest

from corral.cli import main
from corral.errors import ControlError, PolicyError, ScenarioError, WriteError
from corral.limits import DEFAULT_LIMITS
from corral.planning.store import FORMAT_VERSION, _digest, load_graph, read_meta, save_graph
from corral.policy import _HEADER, export_policy, load_policy

from .conftest import small_dict
from .test_scenario_cli import write

ROOT = Path(__file__).resolve().parents[1]
GIB = 1 << 30


@pytest.fixture(scope="module")
def small_fp(small_planned):
    from corral.control import build_feedback, control_config

    return build_feedback(small_planned.plan, control_config(small_planned.scenario))


@pytest.fixture(scope="module")
def files(small_planned, small_fp, tmp_path_factory):
    d = tmp_path_factory.mktemp("trust")
    return {"cspace": save_graph(d / "cspace.npz", small_planned.graph),
            "npz": export_policy(small_fp, d / "policy.npz"),
            "json": export_policy(small_fp, d / "policy.json"),
            "scenario": write(d, small_dict())}


# -- bombs -----------------------------------------------------------------------------------

def write_bomb(path: Path, member: str, shape: tuple[int, ...], others: dict | None = None,
               data_bytes: int | None = None) -> Path:
    """An .npz whose ``member`` really inflates to its declared array of zeros
    (``data_bytes``, default the shape's size) while the file stays ~1000x smaller. Deflate
    blocks of one zero chunk after a full flush repeat byte for byte, so one is compressed and
    repeated (seconds, not minutes); the zip's CRC is computed over the real data."""
    chunk = bytes(1 << 24)

    class Repeating:
        def __init__(self):
            self.c = zlib.compressobj(9, zlib.DEFLATED, -15)
            self.n, self.cache = 0, None

        def compress(self, data):
            if data is chunk:
                self.n += 1
                if self.cache is not None:
                    return self.cache
                out = self.c.compress(data) + self.c.flush(zlib.Z_FULL_FLUSH)
                if self.n == 2:
                    self.cache = out
                return out
            return self.c.compress(data) + self.c.flush(zlib.Z_FULL_FLUSH)

        def flush(self, *args):
            return self.c.flush()

    hdr = io.BytesIO()
    np.lib.format.write_array_header_1_0(hdr, {"descr": "<f8", "fortran_order": False,
                                               "shape": shape})
    total = int(np.prod(shape)) * 8 if data_bytes is None else data_bytes
    orig = zipfile._get_compressor
    zipfile._get_compressor = lambda *a, **k: Repeating()
    try:
        with zipfile.ZipFile(path, "w", compression=zipfile.ZIP_DEFLATED) as z:
            with z.open(member + ".npy", "w", force_zip64=True) as f:
                f.write(hdr.getvalue())
                left = total
                while left >= len(chunk):
                    f.write(chunk)
                    left -= len(chunk)
                if left:
                    f.write(bytes(left))
    finally:
        zipfile._get_compressor = orig
    with zipfile.ZipFile(path, "a", compression=zipfile.ZIP_DEFLATED) as z:
        for k, v in (others or {}).items():
            b = io.BytesIO()
            np.save(b, v, allow_pickle=False)
            z.writestr(k + ".npy", b.getvalue())
    return path


def run_bounded(code: str, *, limit: int = GIB, timeout: float = 120
                ) -> subprocess.CompletedProcess:
    """Run ``code`` in a fresh interpreter whose address space is capped at ``limit`` bytes:
    a reader that inflates a bomb fails there (MemoryError) instead of eating the machine."""
    pre = ("import resource\n"
           f"resource.setrlimit(resource.RLIMIT_AS, ({limit}, {limit}))\n")
    env = dict(os.environ, OPENBLAS_NUM_THREADS="1", OMP_NUM_THREADS="1",
               PYTHONPATH=str(ROOT / "src"))
    return subprocess.run([sys.executable, "-c", pre + textwrap.dedent(code)],
                          capture_output=True, text=True, timeout=timeout, env=env)


def _others(path: Path) -> dict:
    with np.load(path, allow_pickle=False) as z:
        return {k: z[k] for k in z.files}


def test_policy_bomb_is_refused_before_decompressing(files, tmp_path):
    """1.5 MB that inflate to 1.5 GB: refused from the zip directory, under a 1 GiB cap."""
    others = _others(files["npz"])
    del others["cell_A"]
    bomb = write_bomb(tmp_path / "bomb.npz", "cell_A", (1_500_000_000 // 32, 4), others)
    assert bomb.stat().st_size < 3_000_000
    r = run_bounded(f"""
        from corral.policy import load_policy
        from corral.errors import PolicyError
        try:
            load_policy({str(bomb)!r})
        except PolicyError as exc:
            print("refused:", exc)
        """)
    assert r.returncode == 0, r.stderr[-2000:]
    assert "refused:" in r.stdout and "max_archive_bytes" in r.stdout


def test_cspace_bomb_is_refused_before_decompressing(files, tmp_path):
    others = _others(files["cspace"])
    del others["edge_A"]
    bomb = write_bomb(tmp_path / "bomb.npz", "edge_A", (1_500_000_000 // 32, 4), others)
    r = run_bounded(f"""
        from corral import scenario_from_dict
        from corral.planning.store import load_graph
        from corral.errors import ScenarioError
        import json
        sc = scenario_from_dict(json.loads({json.dumps(small_dict())!r}))
        try:
            load_graph({str(bomb)!r}, sc)
        except ScenarioError as exc:
            print("refused:", exc)
        """)
    assert r.returncode == 0, r.stderr[-2000:]
    assert "refused:" in r.stdout and "max_archive_bytes" in r.stdout


def test_compression_ratio_bomb_below_the_size_limit(files, tmp_path):
    """256 MB of zeros in 260 kB: below max_archive_bytes, refused by the archive's ratio."""
    others = _others(files["npz"])
    del others["cell_A"]
    bomb = write_bomb(tmp_path / "ratio.npz", "cell_A", (256_000_000 // 32, 4), others)
    with pytest.raises(PolicyError, match="max_compression_ratio"):
        load_policy(bomb)


def test_a_huge_declared_shape_is_refused_from_the_header(files, tmp_path):
    """A .npy header declaring 1.6 GB over a few bytes: the old reader allocated the array
    first (MemoryError under the cap); now the declared size is compared with the member's."""
    others = _others(files["npz"])
    del others["cell_A"]
    f = write_bomb(tmp_path / "shape.npz", "cell_A", (50_000_000, 4), others, data_bytes=64)
    r = run_bounded(f"""
        from corral.policy import load_policy
        from corral.errors import PolicyError
        try:
            load_policy({str(f)!r})
        except PolicyError as exc:
            print("refused:", exc)
        """)
    assert r.returncode == 0, r.stderr[-2000:]
    assert "refused:" in r.stdout and "declares shape (50000000, 4)" in r.stdout


def test_shapes_that_disagree_are_refused_before_decompressing(files, tmp_path):
    """cell_slice of 10**7 cells next to a 146-cell policy: refused from the headers."""
    data = _others(files["npz"])
    data["cell_slice"] = np.zeros(10_000_000, np.int64)
    f = tmp_path / "big.npz"
    np.savez_compressed(f, **data)
    with pytest.raises(PolicyError, match="size disagrees with the other arrays' .10000000"):
        load_policy(f, limits=DEFAULT_LIMITS.with_(max_compression_ratio=1e6))
    g = _others(files["cspace"])
    g["cell_radius"] = np.zeros(10_000_000)
    h = tmp_path / "big_cspace.npz"
    np.savez_compressed(h, **g)
    with pytest.raises(ScenarioError, match="'cell_radius' has shape .10000000,."):
        read_meta(h, limits=DEFAULT_LIMITS.with_(max_compression_ratio=1e6))


def test_archive_members_are_checked(files, tmp_path):
    data = _others(files["npz"])
    f = tmp_path / "extra.npz"
    np.savez(f, **data, surprise=np.zeros(3))
    with pytest.raises(PolicyError, match="unexpected archive member 'surprise.npy'"):
        load_policy(f)
    g = tmp_path / "obj.npz"
    data["rho"] = np.array([object()] * len(data["rho"]), dtype=object)
    np.savez(g, **data, allow_pickle=True)
    with pytest.raises(PolicyError, match="Python objects"):
        load_policy(g)


def test_json_policy_size_and_nesting(files, tmp_path):
    with pytest.raises(PolicyError, match="max_input_bytes"):
        load_policy(files["json"], limits=DEFAULT_LIMITS.with_(max_input_bytes=1000))
    many = tmp_path / "many.json"
    many.write_text(json.dumps({**json.loads(files["json"].read_text()),
                                "note": [[]] * 5_000_000}))
    with pytest.raises(PolicyError, match="max_document_items"):
        load_policy(many)
    doc = json.loads(files["json"].read_text())
    deep = tmp_path / "deep.json"
    deep.write_text(json.dumps({**doc, "note": "[" * 100_000 + "]" * 100_000})
                    .replace('"' + "[" * 100_000 + "]" * 100_000 + '"',
                             "[" * 100_000 + "]" * 100_000))
    with pytest.raises(PolicyError, match="max_nesting"):
        load_policy(deep)
    nested = tmp_path / "nested.json"
    inner: list = []
    x = inner
    for _ in range(100):
        x.append([])
        x = x[0]
    nested.write_text(json.dumps({**doc, "note": inner}))
    with pytest.raises(PolicyError, match="max_nesting = 64"):
        load_policy(nested)


def test_cspace_meta_nesting(files, tmp_path):
    data = _others(files["cspace"])
    meta = json.loads(str(data.pop("meta")))
    deep: list = []
    x = deep
    for _ in range(100):
        x.append([])
        x = x[0]
    meta["stats"] = {"deep": deep}
    f = tmp_path / "deep.npz"
    np.savez_compressed(f, meta=np.array(json.dumps(meta)), **data)
    with pytest.raises(ScenarioError, match="max_nesting"):
        read_meta(f)


# -- digests and checksums -------------------------------------------------------------------

@pytest.mark.parametrize("key,value", [("clearance", 0.5), ("tol", {"feas": 1.0}),
                                       ("cells", 3), ("stats", {})])
def test_cspace_digest_covers_meta(files, small_planned, tmp_path, key, value):
    """Before, meta was outside the digest: a file claiming another clearance loaded."""
    data = _others(files["cspace"])
    meta = json.loads(str(data.pop("meta")))
    if isinstance(value, dict) and key == "tol":
        value = {**meta["tol"], **value}
    meta[key] = value
    f = tmp_path / "m.npz"
    np.savez_compressed(f, meta=np.array(json.dumps(meta)), **data)
    with pytest.raises(ScenarioError):
        load_graph(f, small_planned.scenario)
    # the same edit with the digest recomputed (an attacker's) passes the digest check
    if key in ("cells", "stats"):
        meta["digest"] = _digest(data, meta)
        np.savez_compressed(f, meta=np.array(json.dumps(meta)), **data)
        load_graph(f, small_planned.scenario)


def test_forged_tolerances_are_refused_as_garbled(files, small_planned, tmp_path):
    """A stored file whose tolerances cannot be tolerances (length 0: the graph's margin
    divides by it), digest recomputed: refused with the loader's own error, not a traceback."""
    data = _others(files["cspace"])
    meta = json.loads(str(data.pop("meta")))
    meta["tol"] = {**meta["tol"], "length": 0.0}
    meta["digest"] = _digest(data, meta)
    f = tmp_path / "t.npz"
    np.savez_compressed(f, meta=np.array(json.dumps(meta)), **data)
    with pytest.raises(ScenarioError, match="bad tolerances"):
        load_graph(f, small_planned.scenario)


def test_old_format_is_refused_with_rebuild(files, small_planned, tmp_path):
    assert FORMAT_VERSION == 2
    data = _others(files["cspace"])
    meta = json.loads(str(data.pop("meta")))
    meta["version"] = 1
    f = tmp_path / "v1.npz"
    np.savez_compressed(f, meta=np.array(json.dumps(meta)), **data)
    with pytest.raises(ScenarioError, match="version 1.*rebuild it with `corral build`"):
        load_graph(f, small_planned.scenario)


@pytest.mark.parametrize("key", sorted(k for k in _HEADER if k != "checksum"))
def test_every_policy_header_field_is_under_the_checksum(files, tmp_path, key):
    """A guard: each header entry changed (type kept) fails the checksum."""
    doc = json.loads(files["json"].read_text())
    v = doc[key]
    doc[key] = (not v if isinstance(v, bool) else v + "x" if isinstance(v, str)
                else v + 1 if isinstance(v, int) else v * 1.5 + 1)
    f = tmp_path / "p.json"
    f.write_text(json.dumps(doc))
    why = {"format": "not a corral policy", "schema_version": "schema version"}
    with pytest.raises(PolicyError, match=why.get(key, "checksum mismatch")):
        load_policy(f)


# -- failing writes --------------------------------------------------------------------------

def _fail_replace(monkeypatch, exc):
    def boom(src, dst):
        raise exc
    monkeypatch.setattr(os, "replace", boom)


@pytest.mark.parametrize("exc", [OSError(errno.ENOSPC, "No space left on device"),
                                 PermissionError(errno.EACCES, "Permission denied")])
def test_save_graph_failing_rename_is_typed_and_leaves_the_old_file(small_planned, tmp_path,
                                                                    monkeypatch, exc):
    f = save_graph(tmp_path / "c.npz", small_planned.graph)
    before = f.read_bytes()
    _fail_replace(monkeypatch, exc)
    with pytest.raises(WriteError, match="cannot write .*c.npz") as ei:
        save_graph(f, small_planned.graph)
    assert ei.value.exit_code == 5
    assert sorted(p.name for p in tmp_path.iterdir()) == ["c.npz"]
    assert f.read_bytes() == before


@pytest.mark.parametrize("ext", ["npz", "json"])
@pytest.mark.parametrize("exc", [OSError(errno.ENOSPC, "No space left on device"),
                                 PermissionError(errno.EACCES, "Permission denied")])
def test_export_failing_rename_is_typed_and_leaves_the_old_file(small_fp, tmp_path,
                                                                monkeypatch, exc, ext):
    f = export_policy(small_fp, tmp_path / f"p.{ext}")
    before = f.read_bytes()
    _fail_replace(monkeypatch, exc)
    with pytest.raises(WriteError) as ei:
        export_policy(small_fp, f)
    assert ei.value.exit_code == 5
    assert sorted(p.name for p in tmp_path.iterdir()) == [f"p.{ext}"]
    assert f.read_bytes() == before


def test_cli_build_and_export_write_failures(files, tmp_path, monkeypatch, capsys):
    scen = files["scenario"]
    folder = tmp_path / "a_folder.npz"
    folder.mkdir()
    for cmd in ("build", "export"):
        assert main(["-q", cmd, str(scen), "--out", str(folder)]) == 2
        err = capsys.readouterr().err
        assert "is a folder" in err and "Traceback" not in err
    assert not any(folder.iterdir())
    out = tmp_path / "c.npz"
    _fail_replace(monkeypatch, OSError(errno.ENOSPC, "No space left on device"))
    assert main(["-q", "build", str(scen), "--out", str(out)]) == 5
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "No space left on device" in err[0]
    assert sorted(p.name for p in tmp_path.iterdir()) == ["a_folder.npz"]


# -- bad query states ------------------------------------------------------------------------

@pytest.mark.parametrize("states", [
    np.zeros((3, 4)), np.zeros((2, 5, 2)), [[1, 2, 3, 4, 5], [1, 2]], np.array([["a"] * 5]),
    np.zeros((2, 5), complex), np.array([[None] * 5]), "x",
])
def test_bad_states_are_control_errors(small_fp, states):
    pol = small_fp.policy
    for q in (pol.velocity_batch, pol.locate, lambda s: pol.cell_velocity(0, s)):
        with pytest.raises(ControlError):
            q(states)
    with pytest.raises(ControlError):
        pol.velocity(np.zeros(4))
    with pytest.raises(ControlError):
        pol.cell_of(["a"] * 5)


def test_non_finite_states(small_fp):
    pol = small_fp.policy
    S = np.array([[np.nan, 1, 0, 3, 3], [np.inf, 1, 0, 3, 3], [2.5, 2.5, np.nan, 3.3, 3.8]])
    assert np.all(np.isnan(pol.velocity_batch(S)))
    assert np.all(pol.locate(S) == -1)
    with pytest.raises(ControlError, match="non-finite"):
        pol.velocity(S[0])
    with pytest.raises(ControlError, match="integers"):
        pol.cell_velocity(0.5, S[:1])
