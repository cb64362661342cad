"""Map files: MovingAI and plain text, the dock rule, and one-line errors for bad maps."""
from pathlib import Path

import pytest

from epsplus_agent.world import MapError, load_map, map_from_text

SHARED = Path(__file__).resolve().parents[2] / "shared" / "maps"


def test_plain_map_with_dock_mark():
    m = map_from_text("..#\n.D.\n...\n")
    assert m.shape == (3, 3) and m.dock == (1, 1) and m.blocked[0, 2]


def test_default_dock_is_nearest_south_west_free_cell():
    m = map_from_text("...\n...\n#..\n")
    assert m.dock == (2, 1)


def test_movingai_map(tmp_path):
    p = tmp_path / "t.map"
    p.write_text("type octile\nheight 2\nwidth 3\nmap\n.@T\nGS.\n")
    m = load_map(p)
    assert m.blocked.tolist() == [[False, True, True], [False, False, False]]
    assert m.dock == (1, 0) and m.name == "t"


@pytest.mark.skipif(not SHARED.exists(), reason="shared maps not present")
def test_public_maps_load():
    m = load_map(SHARED / "den312d.map")
    assert m.shape == (81, 65) and not m.blocked[m.dock]


@pytest.mark.parametrize("text,needle", [
    ("type octile\nheight 3\nwidth 3\nmap\n...\n...\n", "header says 3 rows"),
    ("..\n...\n", "row 1 has 3 cells"),
    ("..x\n", "unknown map character 'x'"),
    ("##\n##\n", "no free cell"),
    ("D.\n.D\n", "more than one dock"),
])
def test_bad_maps_give_one_line(text, needle):
    with pytest.raises(MapError) as err:
        map_from_text(text)
    assert needle in str(err.value) and "\n" not in str(err.value)


def test_dock_on_obstacle_or_outside():
    with pytest.raises(MapError, match="on an obstacle"):
        map_from_text("#.\n..\n", dock=(0, 0))
    with pytest.raises(MapError, match="outside"):
        map_from_text("..\n..\n", dock=(5, 0))


def test_missing_file(tmp_path):
    with pytest.raises(MapError, match="not found"):
        load_map(tmp_path / "nope.map")
