"""Hostile and oversized map inputs end in a MapError, quickly and in bounded memory.

Corral issue 14 (inputs and trust), maps: YAML aliases ("billion laughs"), deep nesting, huge
image and grid headers, huge grids, fragmented grids, deep or huge JSON/WKT, polygons with too
many vertices, oversized and undecodable files. Loads that could eat the machine on a
regression run in a subprocess under ``RLIMIT_AS = 1 GiB`` and a timeout, so a regression fails
the test instead.
"""

from __future__ import annotations

import json
import logging
import struct
import subprocess
import sys
import textwrap
import zlib
from pathlib import Path

import numpy as np
import pytest
import shapely
from PIL import Image
from shapely.geometry import Polygon, box

from corral.errors import MapError
from corral.limits import DEFAULT_LIMITS, Limits
from corral.maps import (
    cell_rectangles,
    grid_rectangles,
    load_map_workspace,
    load_obstacles_file,
    min_rectangles,
    read_grid,
)

DATA = Path(__file__).resolve().parent / "data"
GiB = 1 << 30

ROS_YAML = ("image: m.pgm\nresolution: 0.5\norigin: [0.0, 0.0, 0.0]\nnegate: 0\n"
            "occupied_thresh: 0.65\nfree_thresh: 0.196\n")


def run_bounded(code: str, *, timeout: float = 60.0, mem: int = GiB
                ) -> subprocess.CompletedProcess:
    """Run ``code`` in a fresh interpreter with at most ``mem`` bytes of address space.

    The code's MapError is printed and turned into exit code 2 (as the CLI does).
    """
    body = textwrap.indent(textwrap.dedent(code).strip(), "    ")
    script = "\n".join([
        "import resource, sys",
        f"resource.setrlimit(resource.RLIMIT_AS, ({mem}, {mem}))",
        "from pathlib import Path",
        "from corral.errors import MapError",
        "from corral.maps import load_map_workspace, load_obstacles_file, read_grid",
        "try:",
        body,
        "except MapError as exc:",
        "    print(exc)",
        "    sys.exit(2)",
    ])
    return subprocess.run([sys.executable, "-c", script], capture_output=True, text=True,
                          timeout=timeout)


def assert_map_error(r: subprocess.CompletedProcess, *words: str) -> str:
    assert r.returncode == 2, f"exit {r.returncode}\nstdout: {r.stdout[-2000:]}\n" \
                              f"stderr: {r.stderr[-2000:]}"
    msg = r.stdout.strip()
    for w in words:
        assert w in msg, msg
    assert len(msg) < 600, msg
    return msg


def write_pgm(folder: Path, pixels: np.ndarray, name: str = "m") -> Path:
    Image.fromarray(np.asarray(pixels, np.uint8)).save(folder / f"{name}.pgm")
    (folder / f"{name}.yaml").write_text(ROS_YAML.replace("m.pgm", f"{name}.pgm"))
    return folder / f"{name}.yaml"


# ------------------------------------------------------------------------------ YAML


def test_billion_laughs_yaml_is_refused_in_bounded_memory(tmp_path):
    lines = ['a: &a ["lol", "lol", "lol", "lol", "lol", "lol", "lol", "lol", "lol"]']
    for prev, name in zip("abcdefgh", "bcdefghi", strict=True):
        lines.append(f"{name}: &{name} [{', '.join(['*' + prev] * 9)}]")
    (tmp_path / "laughs.yaml").write_text("\n".join(lines) + "\nimage: m.pgm\nresolution: *i\n")
    assert (tmp_path / "laughs.yaml").stat().st_size < 1100
    r = run_bounded(f"load_map_workspace({{'map': 'laughs.yaml'}}, Path({str(tmp_path)!r}))",
                    timeout=30)
    assert_map_error(r, "laughs.yaml", "[workspace.map]", "alias")


def test_any_yaml_alias_is_refused(tmp_path):
    write_pgm(tmp_path, np.full((3, 3), 254))
    (tmp_path / "m.yaml").write_text(ROS_YAML.replace("resolution: 0.5", "resolution: &r 0.5")
                                     + "copy: *r\n")
    with pytest.raises(MapError, match=r"line 7: YAML aliases \(\*r\)"):
        load_map_workspace({"map": "m.yaml"}, tmp_path)


@pytest.mark.parametrize("depth", [100, 20_000])
def test_deeply_nested_yaml_is_refused(tmp_path, depth):
    write_pgm(tmp_path, np.full((3, 3), 254))
    (tmp_path / "m.yaml").write_text(ROS_YAML + "extra: " + "[" * depth + "]" * depth + "\n")
    with pytest.raises(MapError, match=f"Limits.max_nesting = {DEFAULT_LIMITS.max_nesting}"):
        load_map_workspace({"map": "m.yaml"}, tmp_path)


def test_oversized_yaml_is_refused_before_parsing(tmp_path):
    write_pgm(tmp_path, np.full((3, 3), 254))
    big = ROS_YAML + "# padding\n" * (DEFAULT_LIMITS.max_yaml_bytes // 10)
    (tmp_path / "m.yaml").write_text(big)
    with pytest.raises(MapError, match="more than Limits.max_yaml_bytes") as e:
        load_map_workspace({"map": "m.yaml"}, tmp_path)
    assert "m.yaml" in str(e.value) and "[workspace.map]" in str(e.value)


@pytest.mark.parametrize("field", ["resolution", "origin", "negate", "mode"])
def test_error_messages_show_values_truncated(tmp_path, field):
    write_pgm(tmp_path, np.full((3, 3), 254))
    huge = "[" + ", ".join(str(i) for i in range(5000)) + "]"
    text = "\n".join(f"{field}: {huge}" if ln.startswith(field + ":") else ln
                     for ln in ROS_YAML.splitlines()) + "\n"
    if field == "mode":
        text += f"mode: {huge}\n"
    (tmp_path / "m.yaml").write_text(text)
    with pytest.raises(MapError, match=field) as e:
        load_map_workspace({"map": "m.yaml"}, tmp_path)
    assert len(str(e.value)) < 400, str(e.value)[:1000]


@pytest.mark.parametrize("value", ["1" * 5000, "1" * 400])
def test_yaml_numbers_python_cannot_use_are_map_errors(tmp_path, value):
    # 5000 digits: PyYAML's int() raises ValueError (Python's digit limit); 400 digits: the
    # int exists but float() overflows
    write_pgm(tmp_path, np.full((3, 3), 254))
    (tmp_path / "m.yaml").write_text(ROS_YAML.replace("resolution: 0.5", f"resolution: {value}"))
    with pytest.raises(MapError, match="resolution|YAML value") as e:
        load_map_workspace({"map": "m.yaml"}, tmp_path)
    assert len(str(e.value)) < 400


# ------------------------------------------------------------------------------ images


def test_pgm_header_claiming_30000_squared_pixels_is_refused_in_bounded_memory(tmp_path):
    (tmp_path / "m.pgm").write_bytes(b"P5\n30000 30000\n255\n" + bytes(1000))
    (tmp_path / "m.yaml").write_text(ROS_YAML)
    r = run_bounded(f"load_map_workspace({{'map': 'm.yaml'}}, Path({str(tmp_path)!r}))",
                    timeout=30)
    assert_map_error(r, "m.yaml", "m.pgm", "900000000 pixels", "Limits.max_map_pixels")


def _png_header_only(path: Path, width: int, height: int) -> None:
    """A PNG whose header claims ``width × height`` grey pixels, with one tiny IDAT chunk."""
    def chunk(kind: bytes, body: bytes) -> bytes:
        return (struct.pack(">I", len(body)) + kind + body
                + struct.pack(">I", zlib.crc32(kind + body) & 0xFFFFFFFF))
    ihdr = struct.pack(">IIBBBBB", width, height, 8, 0, 0, 0, 0)
    path.write_bytes(b"\x89PNG\r\n\x1a\n" + chunk(b"IHDR", ihdr)
                     + chunk(b"IDAT", zlib.compress(bytes(width + 1))) + chunk(b"IEND", b""))


def test_png_size_is_checked_from_the_header_before_decoding(tmp_path, monkeypatch):
    # 9000 x 9000 = 81 M pixels: below Pillow's own bomb warning (89 M), above max_map_pixels
    _png_header_only(tmp_path / "m.png", 9000, 9000)
    (tmp_path / "m.yaml").write_text(ROS_YAML.replace("m.pgm", "m.png"))

    from PIL import ImageFile

    def no_decoding(self):
        raise AssertionError("pixels decoded before the size check")

    monkeypatch.setattr(ImageFile.ImageFile, "load", no_decoding)
    with pytest.raises(MapError, match=r"9000 x 9000 = 81,000,000 pixels .*max_map_pixels"):
        read_grid(tmp_path / "m.yaml")
    small = write_pgm(tmp_path, np.full((30, 30), 254), name="s")
    with pytest.raises(MapError, match="30 x 30 = 900 pixels"):
        read_grid(small, limits=Limits(max_map_pixels=899))


def test_pillow_decompression_bomb_error_is_a_map_error(tmp_path):
    # with max_map_pixels raised past Pillow's own limit, Pillow refuses the image at open
    (tmp_path / "m.pgm").write_bytes(b"P5\n30000 30000\n255\n" + bytes(1000))
    (tmp_path / "m.yaml").write_text(ROS_YAML)
    with pytest.raises(MapError, match="cannot read image .*decompression bomb"):
        read_grid(tmp_path / "m.yaml", limits=Limits(max_map_pixels=10**10))


def test_image_file_size_is_checked(tmp_path):
    path = write_pgm(tmp_path, np.full((40, 40), 254))
    with pytest.raises(MapError, match="image .* is 1.*more than Limits.max_input_bytes"):
        read_grid(path, limits=Limits(max_input_bytes=1000))


# ------------------------------------------------------------------------------ Moving AI


def test_movingai_header_is_checked_before_the_rows(tmp_path):
    (tmp_path / "m.map").write_text("type octile\nheight 100000\nwidth 100000\nmap\n....\n")
    with pytest.raises(MapError, match=r"100000 x 100000 = 10,000,000,000 cells.*max_map_pixels"):
        read_grid(tmp_path / "m.map")
    (tmp_path / "s.map").write_text("type octile\nheight 3\nwidth 4\nmap\n....\n....\n....\n")
    assert read_grid(tmp_path / "s.map", limits=Limits(max_map_pixels=12)).shape == (3, 4)
    with pytest.raises(MapError, match="3 x 4 = 12 cells"):
        read_grid(tmp_path / "s.map", limits=Limits(max_map_pixels=11))


def test_movingai_non_ascii_byte_is_named(tmp_path):
    (tmp_path / "m.map").write_bytes(b"type octile\nheight 2\nwidth 2\nmap\n..\n.\xe9\n")
    with pytest.raises(MapError, match=r"byte 37 is not ASCII"):
        read_grid(tmp_path / "m.map")


# ------------------------------------------------------------------------------ big grids


def test_grid_above_max_grid_cells_is_coarsened_conservatively(caplog):
    fine = read_grid(DATA / "golden.yaml")  # 10 x 7 cells of 0.5 m
    limits = Limits(max_grid_cells=20)
    with caplog.at_level(logging.WARNING, logger="corral.maps"):
        boundary, obs, _ = load_map_workspace({"map": "golden.yaml"}, DATA, limits=limits)
    assert "coarsened conservatively by 2 to 5 x 4 cells at 1 m" in caplog.text
    fine_boundary = box(-2.0, 1.0, 3.0, 4.5)
    coarse_boundary = Polygon(boundary)
    # lower-left corner kept, 5 x 4 cells of 1 m: one row beyond the 7-row map at the top
    assert coarse_boundary.symmetric_difference(box(-2.0, 1.0, 3.0, 5.0)).area < 1e-12
    fine_blocked = shapely.union_all([Polygon(p) for p in
                                      _polys(fine, cell_rectangles(fine.blocked))])
    coarse_blocked = shapely.union_all([Polygon(p) for p in obs])
    # obstacles only grow: every fine obstacle is inside a coarse one ...
    assert fine_blocked.difference(coarse_blocked).area < 1e-12
    # ... so the coarse free space lies inside the fine free space
    coarse_free = coarse_boundary.difference(coarse_blocked)
    fine_free = fine_boundary.difference(fine_blocked)
    assert coarse_free.difference(fine_free).area < 1e-12
    # and no more than needed: each coarse cell that is blocked holds a fine obstacle or lies
    # partly outside the map
    for i in range(4):
        for j in range(5):
            cell = box(-2.0 + j, 1.0 + i, -1.0 + j, 2.0 + i)
            if coarse_blocked.buffer(-1e-9).intersects(cell.centroid):
                assert (cell.intersection(fine_blocked).area > 0
                        or cell.difference(fine_boundary).area > 0), (i, j)
    assert coarse_free.area > 0


def _polys(grid, rects):
    from corral.maps import rectangle_polygons
    return rectangle_polygons(grid, rects)


def test_4000_square_building_map_loads_in_bounded_time_and_memory(tmp_path):
    # a 200 m building at 5 cm: rooms of 5 m, 15 cm walls with doors, furniture, unknown
    # outside; 16 M pixels -> coarsened by 2 (max_grid_cells = 4 M)
    code = f"""
        import time, numpy as np
        from PIL import Image
        N = 4000
        img = np.full((N, N), 254, np.uint8)
        for k in range(0, N, 100):
            img[k:k + 3, :] = 0
            img[:, k:k + 3] = 0
        for k in range(0, N, 100):
            img[k:k + 3, 40:58] = 254
            img[40:58, k:k + 3] = 254
        rng = np.random.default_rng(0)
        for i, j in rng.integers(0, N - 20, (3000, 2)):
            img[i:i + 12, j:j + 16] = 0
        img[:, :120] = 205
        folder = Path({str(tmp_path)!r})
        Image.fromarray(img).save(folder / "b.pgm")
        (folder / "b.yaml").write_text("image: b.pgm\\nresolution: 0.05\\norigin: [0, 0, 0]\\n"
                                       "negate: 0\\noccupied_thresh: 0.65\\nfree_thresh: 0.196\\n")
        del img
        t = time.perf_counter()
        boundary, obs, _ = load_map_workspace({{"map": "b.yaml"}}, folder)
        print(len(obs), round(time.perf_counter() - t, 2), boundary.max(axis=0).tolist())
        """
    r = run_bounded(code, timeout=120)
    assert r.returncode == 0, r.stderr[-2000:]
    n, seconds, top = r.stdout.split(maxsplit=2)
    assert 1000 < int(n) <= DEFAULT_LIMITS.max_obstacles
    assert float(seconds) < 60
    assert "coarsened conservatively by 2 to 2000 x 2000 cells at 0.1 m" in r.stderr
    assert json.loads(top) == pytest.approx([200.0, 200.0])


def test_fragmented_2000_square_map_is_refused_quickly(tmp_path):
    # random noise: every cover needs ~500 k rectangles; refused from the corner bound
    rng = np.random.default_rng(0)
    write_pgm(tmp_path, np.where(rng.random((2000, 2000)) < 0.5, 0, 254))
    r = run_bounded(f"load_map_workspace({{'map': 'm.yaml'}}, Path({str(tmp_path)!r}))",
                    timeout=30)
    assert_map_error(r, "m.yaml", "rectangles", "Limits.max_obstacles = 50,000")


def test_rectangle_count_cap_applies_after_the_cover(tmp_path):
    # a blocked lattice around 900 free holes: 4 convex corners (the lower bound is 1) but
    # 62 rectangles (31 row and 31 column walls), so the count after the cover is checked too
    B = np.full((61, 61), 254, np.uint8)
    B[::2, :] = 0
    B[:, ::2] = 0
    path = write_pgm(tmp_path, B)
    assert min_rectangles(read_grid(path).blocked) == 1
    with pytest.raises(MapError, match=r"make 62 rectangles, more than Limits.max_obstacles = 20"):
        load_map_workspace({"map": "m.yaml"}, tmp_path, limits=Limits(max_obstacles=20))
    # 25 isolated blocked cells: refused from the bound, before any rectangle is made
    iso = np.full((9, 9), 254, np.uint8)
    iso[::2, ::2] = 0
    write_pgm(tmp_path, iso, name="iso")
    with pytest.raises(MapError, match=r"at least 25 rectangles .*max_obstacles = 24"):
        load_map_workspace({"map": "iso.yaml"}, tmp_path, limits=Limits(max_obstacles=24))


def test_min_rectangles_bounds_every_cover_from_below():
    rng = np.random.default_rng(3)
    for _ in range(200):
        B = rng.random(tuple(rng.integers(1, 25, 2))) < rng.random()
        lb = min_rectangles(B)
        assert lb <= len(grid_rectangles(B)) <= len(cell_rectangles(B))
        assert lb <= len(grid_rectangles(B, overlap=False))
    iso = np.zeros((9, 9), bool)
    iso[::2, ::2] = True  # 25 isolated cells: 25 rectangles are needed and the bound says so
    assert min_rectangles(iso) == 25 == len(grid_rectangles(iso))
    diag = np.eye(4, dtype=bool)  # touching corners count for both cells
    assert min_rectangles(diag) == 4


# ------------------------------------------------------------------------------ polygon files


def square(x: float, y: float, s: float = 1.0) -> list[list[float]]:
    return [[x, y], [x + s, y], [x + s, y + s], [x, y + s], [x, y]]


def feature_collection(rings: list[list[list[float]]], **props) -> dict:
    return {"type": "FeatureCollection",
            "features": [{"type": "Feature", "properties": props,
                          "geometry": {"type": "Polygon", "coordinates": [r]}} for r in rings]}


def test_deep_json_is_refused_not_a_recursion_error(tmp_path):
    (tmp_path / "deep.geojson").write_text('{"type": "Feature", "properties": '
                                           + '{"a": ' * 100_000 + "1" + "}" * 100_000 + "}")
    with pytest.raises(MapError, match="nested deeper than Limits.max_nesting"):
        load_obstacles_file(tmp_path / "deep.geojson", key="workspace.obstacles_file")


def test_json_nesting_is_bounded_by_max_nesting(tmp_path):
    doc = feature_collection([square(0, 0)])
    deep: dict = {}
    node = deep
    for _ in range(DEFAULT_LIMITS.max_nesting):
        node["a"] = {}
        node = node["a"]
    doc["features"][0]["properties"] = deep
    (tmp_path / "o.geojson").write_text(json.dumps(doc))
    with pytest.raises(MapError, match="nested deeper than Limits.max_nesting = 64"):
        load_obstacles_file(tmp_path / "o.geojson", key="workspace.obstacles_file")
    ext, _ = load_obstacles_file(tmp_path / "o.geojson", key="k",
                                 limits=Limits(max_nesting=DEFAULT_LIMITS.max_nesting + 4))
    assert len(ext) == 1


def test_deep_wkt_is_refused_not_a_crash(tmp_path):
    # GEOS parses collections recursively: 100 000 levels crash the interpreter (SIGSEGV)
    n = 100_000
    (tmp_path / "deep.wkt").write_text("GEOMETRYCOLLECTION (" * n + ")" * n)
    r = run_bounded(f"load_obstacles_file(Path({str(tmp_path / 'deep.wkt')!r}), "
                    "key='workspace.obstacles_file')", timeout=30)
    assert_map_error(r, "deep.wkt", "[workspace.obstacles_file]", "nested 100000 deep",
                     "Limits.max_nesting")


def test_json_of_many_empty_lists_is_refused_before_parsing(tmp_path):
    # 16 MiB of "[]," parses into ~0.4 GiB of lists: refused from the item count
    (tmp_path / "lists.json").write_bytes(b"[" + b"[]," * (16 * 2**20 // 3) + b"[]]")
    r = run_bounded(f"load_obstacles_file(Path({str(tmp_path / 'lists.json')!r}), "
                    "key='workspace.obstacles_file')", timeout=30, mem=GiB // 2 + (1 << 28))
    assert_map_error(r, "lists.json", "JSON values", "Limits.max_document_items")


def test_polygon_with_ten_thousand_vertices_is_refused(tmp_path):
    t = np.linspace(0.0, 2 * np.pi, 10_000, endpoint=False)
    ring = np.column_stack([10 + 5 * np.cos(t), 10 + 5 * np.sin(t)]).tolist()
    (tmp_path / "o.geojson").write_text(json.dumps(feature_collection([ring + ring[:1]])))
    with pytest.raises(MapError, match=r"feature 0: a ring has 10,000 vertices, more than "
                                       r"Limits.max_polygon_vertices = 5,000"):
        load_obstacles_file(tmp_path / "o.geojson", key="workspace.obstacles_file")
    wkt = "POLYGON ((" + ", ".join(f"{x} {y}" for x, y in ring + ring[:1]) + "))"
    (tmp_path / "o.wkt").write_text(wkt)
    with pytest.raises(MapError, match="10,000 vertices"):
        load_obstacles_file(tmp_path / "o.wkt", key="workspace.obstacles_file")


def test_polygon_and_vertex_counts_are_bounded(tmp_path):
    (tmp_path / "o.geojson").write_text(json.dumps(
        feature_collection([square(3 * i, 0) for i in range(5)])))
    key = "workspace.obstacles_file"
    assert len(load_obstacles_file(tmp_path / "o.geojson", key=key)[0]) == 5
    with pytest.raises(MapError, match="5 features, more than Limits.max_obstacles = 4"):
        load_obstacles_file(tmp_path / "o.geojson", key=key, limits=Limits(max_obstacles=4))
    with pytest.raises(MapError, match="16 vertices, more than Limits.max_total_vertices = 15"):
        load_obstacles_file(tmp_path / "o.geojson", key=key,
                            limits=Limits(max_total_vertices=15))
    multi = {"type": "MultiPolygon", "coordinates": [[square(3 * i, 0)] for i in range(5)]}
    (tmp_path / "m.geojson").write_text(json.dumps(multi))
    with pytest.raises(MapError, match="5 polygons, more than Limits.max_obstacles = 4"):
        load_obstacles_file(tmp_path / "m.geojson", key=key, limits=Limits(max_obstacles=4))
    lines = "\n".join(f"POLYGON (({3 * i} 0, {3 * i + 1} 0, {3 * i + 1} 1, {3 * i} 0))"
                      for i in range(5))
    (tmp_path / "o.wkt").write_text(lines)
    with pytest.raises(MapError, match="5 geometries, more than Limits.max_obstacles = 4"):
        load_obstacles_file(tmp_path / "o.wkt", key=key, limits=Limits(max_obstacles=4))
    with pytest.raises(MapError, match="JSON values.*max_document_items = 20"):
        load_obstacles_file(tmp_path / "o.geojson", key=key,
                            limits=Limits(max_document_items=20))


def test_file_size_is_checked_before_reading(tmp_path, monkeypatch):
    (tmp_path / "o.geojson").write_text(json.dumps(feature_collection([square(0, 0)])))
    import builtins
    real_open = builtins.open

    def watched_open(file, *a, **k):
        if isinstance(file, str | Path):
            assert Path(file) != tmp_path / "o.geojson", "file opened before the size check"
        return real_open(file, *a, **k)

    monkeypatch.setattr(builtins, "open", watched_open)
    with pytest.raises(MapError, match=r"\[workspace.obstacles_file\] the polygon file is "
                                       r"\d+ bytes, more than Limits.max_input_bytes = 100"):
        load_obstacles_file(tmp_path / "o.geojson", key="workspace.obstacles_file",
                            limits=Limits(max_input_bytes=100))


@pytest.mark.parametrize("name", ["o.geojson", "o.wkt", "m.yaml"])
def test_non_utf8_files_are_map_errors_naming_the_byte(tmp_path, name):
    (tmp_path / name).write_bytes(b"POLYGON ((0 0, 1 0, 1 1, 0 0)) \xff\xfe")
    with pytest.raises(MapError, match=r"not valid UTF-8 text: byte 31 \(b'\\xff\\xfe'\.\.\.\)"):
        if name == "m.yaml":
            load_map_workspace({"map": name}, tmp_path)
        else:
            load_obstacles_file(tmp_path / name, key="workspace.obstacles_file")


def test_scenario_limits_reach_the_map_readers(tmp_path, caplog):
    from corral.scenario import load_scenario, scenario_from_dict

    sc = load_scenario(DATA / "golden.toml")
    (tmp_path / "o.geojson").write_text(json.dumps(feature_collection([square(0.5, 1.5, 0.2)])))
    data = {"workspace": {"boundary": [[-2, 1], [3, 1], [3, 4.5], [-2, 4.5]],
                          "obstacles_file": "o.geojson"},
            "abstraction": {"slice_deg": 90, "width": [0.3, 0.8], "height": [0.3, 0.8],
                            "w_plus_h": [0.6, 1.4]},
            "start": {"x": -1.2, "y": 1.65, "theta_deg": 0, "width": 0.4, "height": 0.4},
            "goal": {"x": 1.5, "y": 2.2, "theta_deg": 0, "width": 0.4, "height": 0.4}}
    assert len(scenario_from_dict(data, base_dir=tmp_path).workspace.obstacle_polygons) == 1
    with pytest.raises(MapError, match=r"\[workspace.obstacles_file\].*max_document_items = 5"):
        scenario_from_dict(data, base_dir=tmp_path, limits=Limits(max_document_items=5))
    data["workspace"] = {"map": "golden.yaml"}
    with caplog.at_level(logging.WARNING, logger="corral.maps"):
        coarse = scenario_from_dict(data, base_dir=DATA, limits=Limits(max_grid_cells=20))
    assert "coarsened conservatively by 2" in caplog.text
    fine = shapely.union_all(sc.workspace.obstacle_polygons)
    assert fine.difference(shapely.union_all(coarse.workspace.obstacle_polygons)).area < 1e-12


def test_fifos_and_devices_are_refused_without_reading(tmp_path):
    # a FIFO blocks a read until someone writes; /dev/zero fills any size limit with zeros
    import os
    os.mkfifo(tmp_path / "fifo.geojson")
    os.mkfifo(tmp_path / "fifo.pgm")
    (tmp_path / "m.yaml").write_text(ROS_YAML.replace("m.pgm", "fifo.pgm"))
    (tmp_path / "z.yaml").write_text(ROS_YAML.replace("m.pgm", "/dev/zero"))
    r = run_bounded(f"load_obstacles_file(Path({str(tmp_path / 'fifo.geojson')!r}), key='k')",
                    timeout=20)
    assert_map_error(r, "fifo.geojson", "not a regular file")
    r = run_bounded(f"read_grid(Path({str(tmp_path / 'm.yaml')!r}))", timeout=20)
    assert_map_error(r, "m.yaml", "fifo.pgm", "not a regular file")
    with pytest.raises(MapError, match="'/dev/zero' named by `image` is not a regular file"):
        read_grid(tmp_path / "z.yaml")
