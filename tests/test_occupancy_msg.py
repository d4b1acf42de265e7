"""Occupancy grids in memory shaped like ROS ``nav_msgs/OccupancyGrid`` (no ROS installed).

The messages here are made from the committed golden maps the way ROS ``map_server`` makes
them (its trinary loader, written out below independently of corral: 100 occupied, 0 free,
-1 unknown, rows flipped so that row 0 is the bottom, the yaw as a quaternion), and must give
exactly the obstacles the YAML + PGM files give.
"""

from __future__ import annotations

import array
import math
from pathlib import Path
from types import SimpleNamespace

import numpy as np
import pytest
import yaml
from PIL import Image

from corral.errors import MapError
from corral.limits import Limits
from corral.maps import grid_from_occupancy_msg, load_map_workspace, read_grid
from corral.scenario import scenario_from_dict

DATA = Path(__file__).resolve().parent / "data"


def map_server_msg(yaml_path: Path) -> dict:
    """The nav_msgs/OccupancyGrid that ROS 1 map_server publishes for a trinary map file."""
    meta = yaml.safe_load(yaml_path.read_text())
    pixels = np.asarray(Image.open(yaml_path.parent / meta["image"]), dtype=float)
    x = 255.0 - pixels if meta["negate"] else pixels
    occ = (255.0 - x) / 255.0
    data = np.where(occ > meta["occupied_thresh"], 100,
                    np.where(occ < meta["free_thresh"], 0, -1)).astype(np.int8)
    data = np.flipud(data)  # map_server: data[MAP_IDX(width, i, height - j - 1)], row 0 bottom
    ox, oy, yaw = meta["origin"]
    return {
        "header": {"frame_id": "map"},
        "info": {
            "resolution": meta["resolution"],
            "width": data.shape[1],
            "height": data.shape[0],
            "origin": {"position": {"x": ox, "y": oy, "z": 0.0},
                       "orientation": {"x": 0.0, "y": 0.0, "z": math.sin(yaw / 2),
                                       "w": math.cos(yaw / 2)}},
        },
        "data": data.ravel().tolist(),
    }


def to_namespace(d):
    if isinstance(d, dict):
        return SimpleNamespace(**{k: to_namespace(v) for k, v in d.items()})
    return d


def assert_same_workspace(a, b):
    (ba, oa, ha), (bb, ob, hb) = a, b
    np.testing.assert_allclose(ba, bb, rtol=0, atol=1e-12)
    assert len(oa) == len(ob) > 0 and ha == hb
    for p, q in zip(oa, ob, strict=True):
        np.testing.assert_allclose(p, q, rtol=0, atol=1e-12)


@pytest.mark.parametrize("name", ["golden.yaml", "golden_yaw.yaml", "golden_negated.yaml"])
def test_message_and_yaml_file_give_identical_obstacles(name):
    from_file = load_map_workspace({"map": name}, DATA)
    msg = map_server_msg(DATA / name)
    assert_same_workspace(load_map_workspace({"map": msg}, DATA), from_file)
    assert_same_workspace(load_map_workspace({"map": to_namespace(msg)}, DATA), from_file)


def test_message_grid_matches_the_file_grid_cell_by_cell():
    g = read_grid(DATA / "golden.yaml")
    m = grid_from_occupancy_msg(map_server_msg(DATA / "golden.yaml"))
    np.testing.assert_array_equal(m.blocked, g.blocked)
    np.testing.assert_array_equal(m.origin, g.origin)
    assert m.resolution == g.resolution
    # row 0 of the message is the bottom row: the golden map's bottom row has one blocked
    # cell, in column 5 (E in tests/test_golden_map.py)
    assert np.flatnonzero(m.blocked[0]).tolist() == [5]


def test_raw_mode_image_and_message_agree(tmp_path):
    # a raw-mode map image holds occupancy percents (255 unknown): the message's data
    values = np.array([[0, 5, 19, 20], [50, 64, 65, 100], [255, 0, 0, 19]], np.uint8)
    Image.fromarray(values).save(tmp_path / "r.pgm")
    (tmp_path / "r.yaml").write_text("image: r.pgm\nresolution: 1.0\norigin: [0, 0, 0]\n"
                                     "negate: 0\noccupied_thresh: 0.65\nfree_thresh: 0.196\n"
                                     "mode: raw\n")
    g = read_grid(tmp_path / "r.yaml")
    data = np.flipud(values.astype(np.int16))
    data[data == 255] = -1
    info = SimpleNamespace(resolution=1.0, width=4, height=3, origin=SimpleNamespace(
        position=SimpleNamespace(x=0.0, y=0.0, z=0.0),
        orientation=SimpleNamespace(x=0.0, y=0.0, z=0.0, w=1.0)))
    m = grid_from_occupancy_msg(SimpleNamespace(info=info, data=data.ravel().tolist()))
    np.testing.assert_array_equal(m.blocked, g.blocked)
    # free only below 100 * free_thresh = 19.6; unknown (-1) is blocked like occupancy
    np.testing.assert_array_equal(m.blocked[::-1], values >= 20)


def simple_msg(data, width, height, *, res=0.5, q=(0.0, 0.0, 0.0, 1.0), x=1.0, y=2.0):
    return {"info": {"resolution": res, "width": width, "height": height,
                     "origin": {"position": {"x": x, "y": y, "z": 0.0},
                                "orientation": dict(zip("xyzw", q, strict=True))}},
            "data": data}


@pytest.mark.parametrize("kind", ["list", "tuple", "int8 array", "array.array", "bytes"])
def test_data_containers_ros_python_bindings_use(kind):
    vals = [0, -1, 100, 0, 19, 20]
    data = {"list": vals, "tuple": tuple(vals), "int8 array": np.array(vals, np.int8),
            "array.array": array.array("b", vals),
            "bytes": np.array(vals, np.int8).tobytes()}[kind]
    g = grid_from_occupancy_msg(simple_msg(data, 3, 2))
    np.testing.assert_array_equal(g.blocked, [[False, True, True], [False, False, True]])
    np.testing.assert_array_equal(g.origin, [1.0, 2.0, 0.0])
    assert g.resolution == 0.5


def test_quaternion_yaw_and_refusals():
    half = math.radians(30) / 2
    g = grid_from_occupancy_msg(simple_msg([0] * 4, 2, 2, q=(0, 0, math.sin(half),
                                                                  math.cos(half))))
    assert g.origin[2] == pytest.approx(math.radians(30), abs=1e-15)
    # an unnormalised quaternion is the same rotation
    g = grid_from_occupancy_msg(simple_msg([0] * 4, 2, 2, q=(0, 0, 2 * math.sin(half),
                                                                  2 * math.cos(half))))
    assert g.origin[2] == pytest.approx(math.radians(30), abs=1e-15)
    with pytest.raises(MapError, match=r"\[workspace.map.info.origin.orientation\] not a "
                                       r"planar rotation: it tilts the map's z axis by 10 deg"):
        grid_from_occupancy_msg(simple_msg([0] * 4, 2, 2, q=(math.sin(math.radians(5)), 0, 0,
                                                             math.cos(math.radians(5)))))
    with pytest.raises(MapError, match="zero quaternion"):
        grid_from_occupancy_msg(simple_msg([0] * 4, 2, 2, q=(0, 0, 0, 0)))


@pytest.mark.parametrize("mutate, key, words", [
    (lambda m: m.update(data=[0] * 5), "workspace.map.data", "has 5 values, expected"),
    (lambda m: m.update(data=[0, 0, 0, 0.5, 0, 0]), "workspace.map.data", "float"),
    (lambda m: m.update(data=[0, 0, 0, True, 0, 0]), "workspace.map.data", "bool"),
    (lambda m: m.update(data=[0, 0, 0, [1], 0, 0]), "workspace.map.data", "list"),
    (lambda m: m.update(data="000000"), "workspace.map.data", "str"),
    (lambda m: m.update(data=np.zeros(6)), "workspace.map.data", "float64"),
    (lambda m: m.update(data=np.zeros((2, 3), np.int8)), "workspace.map.data", "has 2 values"),
    (lambda m: m.update(data=[0, 0, 0, 101, 0, 0]), "workspace.map.data", "value 101 at index 3"),
    (lambda m: m.update(data=[0, -2, 0, 0, 0, 0]), "workspace.map.data", "value -2 at index 1"),
    (lambda m: m.update(data=None), "workspace.map.data", "NoneType"),
    (lambda m: m.pop("data"), "workspace.map.data", "missing `data`"),
    (lambda m: m["info"].update(resolution=0.0), "workspace.map.info.resolution", "> 0"),
    (lambda m: m["info"].update(resolution=math.nan), "workspace.map.info.resolution", "finite"),
    (lambda m: m["info"].update(resolution="0.5"), "workspace.map.info.resolution", "'0.5'"),
    (lambda m: m["info"].update(width=3.0), "workspace.map.info.width", "positive integer"),
    (lambda m: m["info"].update(width=True), "workspace.map.info.width", "positive integer"),
    (lambda m: m["info"].update(height=-2), "workspace.map.info.height", "positive integer"),
    (lambda m: m["info"].pop("origin"), "workspace.map.info.origin", "missing `origin`"),
    (lambda m: m["info"]["origin"]["position"].update(x=math.inf),
     "workspace.map.info.origin.position.x", "finite"),
    (lambda m: m["info"]["origin"]["orientation"].pop("w"),
     "workspace.map.info.origin.orientation.w", "missing `w`"),
])
def test_invalid_messages_name_the_field(mutate, key, words):
    msg = simple_msg([0] * 6, 3, 2)
    mutate(msg)
    with pytest.raises(MapError) as e:
        load_map_workspace({"map": msg}, DATA)
    assert f"[{key}]" in str(e.value) and words in str(e.value), str(e.value)


def test_size_is_checked_before_the_data_is_touched():
    class Untouchable:
        def __len__(self):
            raise AssertionError("data read before the size check")

    msg = simple_msg(Untouchable(), 100_000, 100_000)
    with pytest.raises(MapError, match=r"\[workspace.map.info.width\] 100000 x 100000 = "
                                       r"10,000,000,000 cells, more than Limits.max_map_pixels"):
        grid_from_occupancy_msg(msg)
    with pytest.raises(MapError, match=r"6 cells, more than Limits.max_map_pixels = 5"):
        grid_from_occupancy_msg(simple_msg([0] * 6, 3, 2), limits=Limits(max_map_pixels=5))


def test_messages_are_coarsened_like_files(caplog):
    msg = map_server_msg(DATA / "golden.yaml")
    limits = Limits(max_grid_cells=20)
    assert_same_workspace(load_map_workspace({"map": msg}, DATA, limits=limits),
                          load_map_workspace({"map": "golden.yaml"}, DATA, limits=limits))
    assert "coarsened conservatively by 2" in caplog.text


def test_a_message_takes_no_resolution_or_origin_and_a_bad_map_value_is_named():
    msg = map_server_msg(DATA / "golden.yaml")
    with pytest.raises(MapError, match=r"\[workspace.resolution\] `resolution` of an "
                                       "OccupancyGrid message comes from its `info`"):
        load_map_workspace({"map": msg, "resolution": 1.0}, DATA)
    with pytest.raises(MapError, match=r"\[workspace.map\] expected a file name or an "
                                       r"OccupancyGrid message .*got 42"):
        load_map_workspace({"map": 42}, DATA)
    big = list(range(100_000))
    with pytest.raises(MapError) as e:
        load_map_workspace({"map": big}, DATA)
    assert len(str(e.value)) < 300


def test_scenario_with_a_message_as_its_map():
    toml = {"name": "msg", "workspace": {"map": map_server_msg(DATA / "golden.yaml"),
                                         "clearance": 0.05},
            "abstraction": {"slice_deg": 30, "slice_offset_deg": -15, "width": [0.3, 0.8],
                            "height": [0.3, 0.8], "w_plus_h": [0.6, 1.4]},
            "start": {"x": -1.2, "y": 1.65, "theta_deg": 0, "width": 0.4, "height": 0.4},
            "goal": {"x": 1.5, "y": 2.2, "theta_deg": 0, "width": 0.4, "height": 0.4}}
    from corral.scenario import load_scenario
    want = load_scenario(DATA / "golden.toml").workspace
    got = scenario_from_dict(toml).workspace
    assert len(got.obstacle_polygons) == len(want.obstacle_polygons)
    for p, q in zip(got.obstacle_polygons, want.obstacle_polygons, strict=True):
        assert p.equals(q)
