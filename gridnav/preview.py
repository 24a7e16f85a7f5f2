"""``gridnav preview``: a top-down map of a grid file's states and moves beside its views.

The map draws each kept cell as a square (over ``map/occupancy`` when the file has one), a
line between the centres of two cells wherever a move joins them, a red wall where two
neighbouring cells are both kept but no move joins them, and a tick at each cell's side
towards which a state's forward move is allowed. The contact sheet shows up to
``rows`` states, evenly spread, with up to ``columns`` of their views (view 0 first; an
invalid view is crossed out).
"""

from dataclasses import dataclass

import cv2
import numpy as np

from .dataset import GridFile
from .errors import GridnavError
from .outputs import atomic_output, refuse_inputs
from .schema import BACKWARD, FORWARD, HEADINGS

#: Largest side of a drawn map, in pixels: a valid but sparse file (two cells far apart)
#: would otherwise ask for terabytes.
MAX_MAP_SIDE_PX = 8192
FREE = (235, 235, 235)
MOVE = (90, 140, 40)
WALL = (40, 40, 210)
TEXT = (30, 30, 30)


def render_preview(path, *, cell_px: int | None = None, rows: int = 6, columns: int = 4, tile: int = 112) -> np.ndarray:
    """(H, W, 3) uint8 BGR preview image of the grid file at ``path``."""
    with GridFile(path) as grid:
        if cell_px is None:
            cell_px = fitting_cell_px(grid.cell, 420)
        top = top_down_map(grid, cell_px)
        sheet = _contact_sheet(grid, rows, columns, tile)
        title = (f"{grid.env_name} ({grid.source}): {grid.num_states} states, {grid.num_views} views of "
                 f"{grid.image_size[1]}x{grid.image_size[0]}, step {grid.grid_step_m:g} m")
    height = max(top.shape[0], sheet.shape[0])
    canvas = np.full((height + 40, top.shape[1] + sheet.shape[1] + 30, 3), 255, dtype=np.uint8)
    canvas[40:40 + top.shape[0], 10:10 + top.shape[1]] = top
    canvas[40:40 + sheet.shape[0], top.shape[1] + 20:top.shape[1] + 20 + sheet.shape[1]] = sheet
    cv2.putText(canvas, title, (10, 26), cv2.FONT_HERSHEY_SIMPLEX, 0.55, TEXT, 1, cv2.LINE_AA)
    return canvas


def fitting_cell_px(cell, side: int, smallest: int = 8, largest: int = 48) -> int:
    """Pixels a cell for a map of cells ``cell`` about ``side`` pixels on its longer side
    (``smallest`` to ``largest``, and never wider than :data:`MAX_MAP_SIDE_PX`)."""
    span = int((cell.max(axis=0) - cell.min(axis=0)).max()) + 3  # the map's margin of one cell a side
    return max(4, min(int(np.clip(side // span, smallest, largest)), MAX_MAP_SIDE_PX // span))


def write_preview(path, out, **options):
    """Render the preview of ``path`` and write it as a PNG at ``out`` (atomically)."""
    refuse_inputs(out, [path])
    image = render_preview(path, **options)
    ok, data = cv2.imencode(".png", image)
    if not ok:
        raise GridnavError(f"{out}: OpenCV could not encode the preview as PNG")
    with atomic_output(out) as tmp:
        tmp.write_bytes(data.tobytes())
    return image.shape


@dataclass(frozen=True)
class MapFrame:
    """Where places fall on a :func:`top_down_map` image: the map spans cells ``lo..hi``
    (one cell of margin around the file's cells) at ``px`` pixels a cell, y up."""

    lo: np.ndarray
    hi: np.ndarray
    px: int
    origin: np.ndarray  # world (x, y) of cell (0, 0)'s centre
    step: float

    @classmethod
    def of(cls, grid: GridFile, px: int) -> "MapFrame":
        cell = grid.cell.astype(np.int64)
        origin = (grid.pose[:, :2] - grid.cell * grid.grid_step_m).mean(axis=0)
        return cls(cell.min(axis=0) - 1, cell.max(axis=0) + 1, int(px), origin, float(grid.grid_step_m))

    @property
    def shape(self) -> tuple[int, int]:
        """(rows, columns) of the map image."""
        nx, ny = self.hi - self.lo + 1
        return int(ny * self.px), int(nx * self.px)

    def cell_pixel(self, c) -> tuple[int, int]:
        """(column, row) of a cell's centre."""
        return int((c[0] - self.lo[0] + 0.5) * self.px), int((self.hi[1] - c[1] + 0.5) * self.px)

    def pixel(self, x: float, y: float) -> tuple[int, int]:
        """(column, row) of the world point (x, y), in metres."""
        cx, cy = (x - self.origin[0]) / self.step, (y - self.origin[1]) / self.step
        return round((cx - self.lo[0] + 0.5) * self.px), round((self.hi[1] - cy + 0.5) * self.px)


def top_down_map(grid: GridFile, px: int) -> np.ndarray:
    cell = grid.cell.astype(np.int64)
    frame = MapFrame.of(grid, px)
    lo, hi = frame.lo, frame.hi
    nx, ny = hi - lo + 1
    if max(nx, ny) * px > MAX_MAP_SIDE_PX:
        fit = MAX_MAP_SIDE_PX // max(nx, ny)
        hint = (f"pass --cell-px {fit} or less" if fit >= 4 else
                "the cells are too far apart to draw; check states/cell with `gridnav validate` and `gridnav info`")
        raise GridnavError(f"{grid.path}: the cells span {nx - 2} x {ny - 2} grid cells, a map of "
                           f"{nx * px} x {ny * px} pixels at {px} pixels a cell (limit {MAX_MAP_SIDE_PX} a side); "
                           f"{hint}")
    image = np.full((ny * px, nx * px, 3), 255, dtype=np.uint8)
    centre = frame.cell_pixel

    if grid.occupancy is not None:
        _draw_occupancy(image, grid, frame)
    for c in np.unique(cell, axis=0):
        u, v = centre(c)
        cv2.rectangle(image, (u - px // 2 + 1, v - px // 2 + 1), (u + px // 2 - 1, v + px // 2 - 1), FREE, -1)
    kept = {tuple(c) for c in cell.tolist()}
    joined = set()
    for action in (FORWARD, BACKWARD):
        target = grid.next_state[:, action]
        ok = target >= 0
        for a, b in zip(cell[ok].tolist(), cell[target[ok]].tolist()):
            joined.add((min(tuple(a), tuple(b)), max(tuple(a), tuple(b))))
    for a, b in joined:
        cv2.line(image, centre(a), centre(b), MOVE, max(1, px // 10), cv2.LINE_AA)
    for a in kept:  # walls between kept neighbours that no move joins
        for d in ((1, 0), (0, 1)):
            b = (a[0] + d[0], a[1] + d[1])
            if b in kept and (a, b) not in joined:
                (ua, va), (ub, vb) = centre(a), centre(b)
                mu, mv = (ua + ub) // 2, (va + vb) // 2
                half = px // 2
                end = ((mu, mv - half), (mu, mv + half)) if d == (1, 0) else ((mu - half, mv), (mu + half, mv))
                cv2.line(image, end[0], end[1], WALL, max(2, px // 8))
    forward_ok = grid.next_state[:, FORWARD] >= 0
    for c, r in zip(cell[forward_ok].tolist(), grid.rotation[forward_ok].tolist()):
        u, v = centre(c)
        du, dv = HEADINGS[r][0], -HEADINGS[r][1]
        cv2.line(image, (u + du * px // 6, v + dv * px // 6), (u + du * px // 3, v + dv * px // 3), TEXT, 1)
    return image


def _draw_occupancy(image, grid, frame: MapFrame):
    """Paint ``map/occupancy`` (255 free, 0 occupied) under the cells, in the same frame."""
    occ = grid.occupancy
    scale = frame.px / frame.step  # pixels per metre
    x0 = frame.origin[0] + (frame.lo[0] - 0.5) * frame.step  # world x of the image's left edge
    y1 = frame.origin[1] + (frame.hi[1] + 0.5) * frame.step  # world y of the image's top edge
    rows, cols = occ.raster.shape
    width, height = max(1, round(cols * occ.resolution * scale)), max(1, round(rows * occ.resolution * scale))
    raster = cv2.resize(np.flipud(occ.raster), (width, height), interpolation=cv2.INTER_NEAREST)
    u0 = round((occ.origin[0] - x0) * scale)
    v0 = round((y1 - (occ.origin[1] + rows * occ.resolution)) * scale)
    h, w = image.shape[:2]
    uu0, vv0, uu1, vv1 = max(u0, 0), max(v0, 0), min(u0 + width, w), min(v0 + height, h)
    if uu0 >= uu1 or vv0 >= vv1:
        return
    patch = raster[vv0 - v0:vv1 - v0, uu0 - u0:uu1 - u0]
    shade = np.where(patch[..., None] > 127, 255, 150).astype(np.uint8)
    image[vv0:vv1, uu0:uu1] = shade


def _contact_sheet(grid: GridFile, rows: int, columns: int, tile: int) -> np.ndarray:
    n, k = grid.num_states, grid.num_views
    states = np.unique(np.linspace(0, n - 1, min(rows, n)).round().astype(int))
    columns = min(columns, k)
    h, w = grid.image_size
    tile_h = max(1, round(tile * h / w))
    label_h = 18
    sheet = np.full((len(states) * (tile_h + label_h), columns * (tile + 4), 3), 255, dtype=np.uint8)
    valid = grid.valid()
    for row, state in enumerate(states):
        views = grid.views(state)
        y = row * (tile_h + label_h)
        c = grid.cell[state]
        cv2.putText(sheet, f"state {state}: cell ({c[0]}, {c[1]}), rotation {grid.rotation[state]}",
                    (2, y + 13), cv2.FONT_HERSHEY_SIMPLEX, 0.4, TEXT, 1, cv2.LINE_AA)
        for col in range(columns):
            x = col * (tile + 4)
            view = cv2.resize(views[col], (tile, tile_h), interpolation=cv2.INTER_AREA)
            view = cv2.cvtColor(view, cv2.COLOR_RGB2BGR)
            if not valid[state, col]:
                view = (view * 0.3 + 170).astype(np.uint8)
                cv2.line(view, (0, 0), (tile - 1, tile_h - 1), WALL, 2)
                cv2.line(view, (tile - 1, 0), (0, tile_h - 1), WALL, 2)
            sheet[y + label_h:y + label_h + tile_h, x:x + tile] = view
    return sheet
