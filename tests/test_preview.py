"""gridnav.preview: the map and its visual language (axes, markers, legend), shared by every picture."""

import numpy as np
from conftest import make_grid

from gridnav.data.dataset import GridFile, write_grid
from gridnav.data.preview import (
    MAP_LEGEND,
    START,
    TARGET,
    MapFrame,
    _sheet_states,
    _state_marker,
    draw_start,
    draw_target,
    legend,
    render_preview,
    top_down_map,
    with_axes,
)


def near(image, colour, tolerance=30):
    return (np.abs(image.astype(int) - list(colour)).sum(axis=-1) < tolerance)


def test_axes_frame_the_map_and_markers_sit_on_world_positions(tmp_path):
    path = tmp_path / "g.h5"
    write_grid(path, make_grid())
    with GridFile(path) as grid:
        frame = MapFrame.of(grid, 20)
        image = top_down_map(grid, 20)
        framed = with_axes(image, frame)
        assert framed.shape[0] > image.shape[0] + 40 and framed.shape[1] > image.shape[1] + 40
        assert (framed[18:18 + image.shape[0], 44:44 + image.shape[1]] == image).all()  # the map, untouched
        pose = grid.pose[5]
        u, v = frame.pixel(float(pose[0]), float(pose[1]))
        _state_marker(image, frame, pose, 3)
        assert (image[v, u - 4] == 255).all()  # the marker's white disc at the state's cell
        start, target = image.copy(), image.copy()
        draw_start(start, (u, v), 5)
        draw_target(target, (u, v), float(pose[2]), 8)
        assert near(start[v - 2:v + 3, u - 2:u + 3], START).all()
        assert near(target, TARGET).any() and not near(target[v - 1:v + 2, u - 1:u + 2], TARGET).all()  # a ring


def test_legends_wrap_to_their_width_and_previews_number_the_sheets_states(tmp_path):
    wide, narrow = legend(MAP_LEGEND, 900), legend(MAP_LEGEND, 200)
    assert wide.shape == (26, 900, 3) and narrow.shape[0] > wide.shape[0] and narrow.shape[1] == 200
    path = tmp_path / "g.h5"
    write_grid(path, make_grid(views=5))
    with GridFile(path) as grid:
        assert _sheet_states(grid, 4) == [0, 9, 18, 27]
    few, more = render_preview(path, rows=2), render_preview(path, rows=6)
    assert more.shape[0] > few.shape[0]  # the sheet grows with its states, the map beside it
