"""Formation shapes, graphs and path files of the ground station (gcs_tools.station.formation_shapes)."""

from __future__ import annotations

import numpy as np
import pytest

from gcs_tools.station.formation_shapes import SHAPES, graph_masks, graph_rows, load_shape, shape_slots
from heliform.config import ConfigError


@pytest.mark.parametrize("shape", SHAPES)
def test_every_shape_gives_distinct_slots_at_least_the_spacing_apart(shape: str) -> None:
    slots = shape_slots(shape, 5, 3.0)
    gaps = [np.linalg.norm(slots[i] - slots[j]) for i in range(5) for j in range(i + 1, 5)]
    assert min(gaps) == pytest.approx(3.0) if shape != "wedge" else min(gaps) >= 3.0


def test_shape_and_graph_files_are_validated_with_their_line(tmp_path) -> None:
    shape = tmp_path / "s.toml"
    shape.write_text("[formation]\nslots_ned_m = [[0, 0, 0], [0, 4, 0]]\n")
    with pytest.raises(ConfigError, match=r"s.toml:2.*slots_ned_m.*\(4, 3\)"):
        load_shape(shape, 4)
    graph = tmp_path / "g.toml"
    graph.write_text("[graph]\nadjacency = [[0, 2], [1, 0]]\nleader = [1, 0]\n")
    with pytest.raises(ConfigError, match=r"g.toml:2.*0 or 1"):
        graph_rows(str(graph), 2)
    adjacency, leader = graph_rows("chain", 3)
    assert graph_masks(adjacency, leader, [1, 2, 3]) == ([0, 0b001, 0b010], [True, False, False])
