"""``gridnav preview``: a top-down map of a grid file's states and moves beside its views.

The map draws each kept cell as a square (over ``map/occupancy`` when the file has one), a
line between the centres of two cells wherever a move joins them, a red wall where two
neighbouring cells are both kept but no move joins them, and a tick at each cell's side
towards which a state's forward move is allowed. The contact sheet shows up to
``rows`` states, evenly spread, with up to ``columns`` of their views (view 0 first; an
invalid view is crossed out). With ``overlay`` (``class`` or ``instance``, for a file with
segmentation) each view is tinted by its label map, one colour per id (the background, id 0,
untinted), and the legend names the ids the sheet shows.
"""

from dataclasses import dataclass

import cv2
import numpy as np

from gridnav.data.dataset import GridFile
from gridnav.data.schema import BACKWARD, FORWARD, HEADINGS
from gridnav.errors import GridFileError, GridnavError
from gridnav.outputs import atomic_output, refuse_inputs

#: Largest side of a drawn map, in pixels: a valid but sparse file (two cells far apart)
#: would otherwise ask for terabytes.
MAX_MAP_SIDE_PX = 8192
FREE = (235, 235, 235)
MOVE = (90, 140, 40)
WALL = (40, 40, 210)
TEXT = (30, 30, 30)

# The visual language of every map gridnav draws (preview, plot-policy, drive and its video),
# BGR: a start is a black dot, a target a magenta ring with a tick toward its heading, a path
# blue where it reached its target and red where it did not, the nominal grid pose orange,
# the policy's expected moves grey arrows; axes in metres, x right and y up, and a legend.
START = (30, 30, 30)
TARGET = (190, 40, 190)
REACHED = (200, 90, 20)
MISSED = (40, 40, 210)
NOMINAL = (20, 140, 240)
POLICY = (105, 105, 105)
#: Rotation r faces r quarter turns counter-clockwise from +x: the words every map's legend uses.
HEADING_NOTE = "heading: rotation 0 faces +x, 1 +y, 2 -x, 3 -y (counter-clockwise)"
FONT = cv2.FONT_HERSHEY_SIMPLEX


OVERLAYS = ("none", "class", "instance")
#: How many label ids the legend of an overlay names (the most common first).
LEGEND_LABELS = 12


def render_preview(path, *, cell_px: int | None = None, rows: int = 6, columns: int = 4, tile: int = 112,
                   overlay: str = "none") -> np.ndarray:
    """(H, W, 3) uint8 BGR preview image of the grid file at ``path``: the map with axes in
    metres, its legend and the states of the contact sheet marked and numbered on it, beside
    the sheet (its views tinted by their ``overlay`` label map, see the module docstring)."""
    if overlay not in OVERLAYS:
        raise GridnavError(f"overlay must be one of {', '.join(OVERLAYS)}, got {overlay!r}")
    with GridFile(path) as grid:
        if overlay != "none" and grid.labels is None:
            raise GridFileError(grid.path, f"has no segmentation to overlay (--overlay {overlay})",
                                "render it with gridnav render-scene --segmentation, or leave --overlay out")
        states = _sheet_states(grid, rows)
        sheet, shown_ids = _contact_sheet(grid, states, columns, tile, overlay)
        shown = min(columns, grid.num_views)
        if cell_px is None:  # the map about as tall as the sheet beside it, less its legend
            cell_px = fitting_cell_px(grid.cell, 620, height=max(260, sheet.shape[0] - 130))
        frame = MapFrame.of(grid, cell_px)
        top = top_down_map(grid, cell_px)
        for number, state in enumerate(states, 1):
            _state_marker(top, frame, grid.pose[state], number)
        mapped = with_axes(top, frame)
        key = legend((*MAP_LEGEND, ("text", TEXT, f"1-{len(states)}: the states at right (arrow: heading)"),
                      ("text", TEXT, HEADING_NOTE), *_label_legend(grid, overlay, shown_ids)),
                     max(mapped.shape[1], 420))
        views = "view" if grid.num_views == 1 else "views"
        title = (f"{grid.env_name} ({grid.source}): {grid.num_states} states, {grid.num_views} {views} per state "
                 f"of {grid.image_size[1]}x{grid.image_size[0]} (showing {shown}), grid step {grid.grid_step_m:g} m")
    left = np.vstack([mapped, np.full((6, mapped.shape[1], 3), 255, np.uint8)])
    left_w = max(left.shape[1], key.shape[1])
    height = max(left.shape[0] + key.shape[0], sheet.shape[0])
    canvas = np.full((height + 40, left_w + sheet.shape[1] + 30, 3), 255, dtype=np.uint8)
    canvas[40:40 + left.shape[0], 10:10 + left.shape[1]] = left
    canvas[40 + left.shape[0]:40 + left.shape[0] + key.shape[0], 10:10 + key.shape[1]] = key
    canvas[40:40 + sheet.shape[0], left_w + 20:left_w + 20 + sheet.shape[1]] = sheet
    cv2.putText(canvas, title, (10, 26), FONT, 0.55, TEXT, 1, cv2.LINE_AA)
    return canvas


def _state_marker(image, frame: "MapFrame", pose, number: int):
    """A numbered white disc at a state's cell with an arrow toward its heading."""
    u, v = frame.pixel(float(pose[0]), float(pose[1]))
    radius = max(6, frame.px // 3)
    direction = np.array([np.cos(pose[2]), -np.sin(pose[2])])
    base = tuple(np.round(np.array([u, v]) + radius * direction).astype(int))
    tip = tuple(np.round(np.array([u, v]) + (radius + max(8, frame.px * 0.6)) * direction).astype(int))
    cv2.arrowedLine(image, base, tip, TEXT, 2, cv2.LINE_AA, tipLength=0.45)
    cv2.circle(image, (u, v), radius, (255, 255, 255), -1, cv2.LINE_AA)
    cv2.circle(image, (u, v), radius, TEXT, 1, cv2.LINE_AA)
    text = str(number)
    scale = 0.35 if radius < 9 else 0.45
    (tw, th), _ = cv2.getTextSize(text, FONT, scale, 1)
    cv2.putText(image, text, (u - tw // 2, v + th // 2), FONT, scale, TEXT, 1, cv2.LINE_AA)


def fitting_cell_px(cell, side: int, smallest: int = 8, largest: int = 48, height: int | None = None) -> int:
    """Pixels a cell for a map of cells ``cell`` about ``side`` pixels on its longer side (or
    within ``side`` wide and ``height`` tall, when given), ``smallest`` to ``largest``, and
    never wider than :data:`MAX_MAP_SIDE_PX`."""
    extent = cell.max(axis=0) - cell.min(axis=0) + 3  # the map's margin of one cell a side
    span = int(extent.max())
    fit = side // span if height is None else min(side // int(extent[0]), height // int(extent[1]))
    return max(4, min(int(np.clip(fit, smallest, largest)), MAX_MAP_SIDE_PX // span))


def png_bytes(image: np.ndarray, out, what: str = "the image") -> bytes:
    """``image`` (BGR) encoded as PNG, or a :class:`GridnavError` naming ``out`` and ``what``."""
    ok, data = cv2.imencode(".png", image)
    if not ok:
        raise GridnavError(f"{out}: OpenCV could not encode {what} as PNG")
    return data.tobytes()


def write_preview(path, out, **options):
    """Render the preview of ``path`` and write it as a PNG at ``out`` (atomically)."""
    refuse_inputs(out, [path])
    image = render_preview(path, **options)
    data = png_bytes(image, out, "the preview")
    with atomic_output(out) as tmp:
        tmp.write_bytes(data)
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
        return cls(cell.min(axis=0) - 1, cell.max(axis=0) + 1, int(px), cell_origin(grid), float(grid.grid_step_m))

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


def cell_origin(grid) -> np.ndarray:
    """World (x, y) of cell (0, 0)'s centre, from the nominal poses (``grid``: anything with
    ``pose``, ``cell`` and ``grid_step_m``)."""
    return (np.asarray(grid.pose)[:, :2] - np.asarray(grid.cell) * grid.grid_step_m).mean(axis=0)


def moves_and_walls(cell: np.ndarray, next_state: np.ndarray) -> tuple[set, list]:
    """(joined, walls) of a grid's cells: the pairs of cells that a forward or backward move
    joins, and the pairs of neighbouring cells (i+1 or j+1) that no move joins."""
    joined = set()
    for action in (FORWARD, BACKWARD):
        target = next_state[:, action]
        ok = target >= 0
        for a, b in zip(cell[ok].tolist(), cell[target[ok]].tolist()):
            joined.add((min(tuple(a), tuple(b)), max(tuple(a), tuple(b))))
    kept = {tuple(c) for c in cell.tolist()}
    walls = [(a, (a[0] + d[0], a[1] + d[1])) for a in sorted(kept) for d in ((1, 0), (0, 1))
             if (a[0] + d[0], a[1] + d[1]) in kept and (a, (a[0] + d[0], a[1] + d[1])) not in joined]
    return joined, walls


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
    joined, walls = moves_and_walls(cell, grid.next_state)
    for a, b in joined:
        cv2.line(image, centre(a), centre(b), MOVE, max(1, px // 10), cv2.LINE_AA)
    for a, b in walls:  # between kept neighbours that no move joins
        (ua, va), (ub, vb) = centre(a), centre(b)
        mu, mv = (ua + ub) // 2, (va + vb) // 2
        half = px // 2
        end = ((mu, mv - half), (mu, mv + half)) if b[0] != a[0] else ((mu - half, mv), (mu + half, mv))
        cv2.line(image, end[0], end[1], WALL, max(2, px // 8))
    forward_ok = grid.next_state[:, FORWARD] >= 0
    for c, r in zip(cell[forward_ok].tolist(), grid.rotation[forward_ok].tolist()):
        u, v = centre(c)
        du, dv = HEADINGS[r][0], -HEADINGS[r][1]
        cv2.line(image, (u + du * px // 6, v + dv * px // 6), (u + du * px // 3, v + dv * px // 3), TEXT, 1)
    return image


def _nice_step(span: float, ticks: int = 5) -> float:
    """A round tick interval (1, 2 or 5 times a power of ten) giving about ``ticks`` ticks."""
    raw = max(span, 1e-9) / ticks
    power = 10 ** np.floor(np.log10(raw))
    return float(next(m * power for m in (1, 2, 5, 10) if m * power >= raw))


def with_axes(image: np.ndarray, frame: MapFrame) -> np.ndarray:
    """``image`` (a map in ``frame``) inside a white margin with axes in metres: x along the
    bottom, y up the left side, round ticks labelled in metres."""
    h, w = image.shape[:2]
    left, bottom, top, right = 44, 34, 18, 10
    canvas = np.full((h + top + bottom, w + left + right, 3), 255, np.uint8)
    canvas[top:top + h, left:left + w] = image
    cv2.rectangle(canvas, (left - 1, top - 1), (left + w, top + h), TEXT, 1)
    x0 = frame.origin[0] + (frame.lo[0] - 0.5) * frame.step
    x1 = frame.origin[0] + (frame.hi[0] + 0.5) * frame.step
    y0 = frame.origin[1] + (frame.lo[1] - 0.5) * frame.step
    y1 = frame.origin[1] + (frame.hi[1] + 0.5) * frame.step
    tick = _nice_step(max(x1 - x0, y1 - y0))
    digits = max(0, -int(np.floor(np.log10(tick)))) if tick < 1 else 0
    for x in np.arange(np.ceil(x0 / tick) * tick, x1 + 1e-9, tick):
        u = left + frame.pixel(float(x), float(frame.origin[1]))[0]
        if left <= u <= left + w:
            cv2.line(canvas, (u, top + h), (u, top + h + 4), TEXT, 1)
            label = f"{x + 0.0:.{digits}f}"  # + 0.0: no "-0"
            cv2.putText(canvas, label, (u - 4 * len(label), top + h + 16), FONT, 0.35, TEXT, 1, cv2.LINE_AA)
    for y in np.arange(np.ceil(y0 / tick) * tick, y1 + 1e-9, tick):
        v = top + frame.pixel(float(frame.origin[0]), float(y))[1]
        if top <= v <= top + h:
            cv2.line(canvas, (left - 5, v), (left - 1, v), TEXT, 1)
            label = f"{y + 0.0:.{digits}f}"
            cv2.putText(canvas, label, (left - 8 - 7 * len(label), v + 4), FONT, 0.35, TEXT, 1, cv2.LINE_AA)
    cv2.putText(canvas, "x (m)", (left + w // 2 - 16, top + h + 30), FONT, 0.4, TEXT, 1, cv2.LINE_AA)
    cv2.putText(canvas, "y (m)", (left - 36, top - 6), FONT, 0.4, TEXT, 1, cv2.LINE_AA)
    return canvas


def draw_start(image, at, size: int):
    """The start marker: a black dot at pixel ``at``."""
    cv2.circle(image, tuple(int(v) for v in at), max(3, size), START, -1, cv2.LINE_AA)


def draw_target(image, at, yaw: float, size: int):
    """The target marker: a magenta ring at pixel ``at`` with a tick toward heading ``yaw``."""
    u, v = (int(a) for a in at)
    radius, width = max(4, size), max(2, size // 4)
    cv2.circle(image, (u, v), radius, TARGET, width, cv2.LINE_AA)
    tip = (round(u + 1.6 * radius * np.cos(yaw)), round(v - 1.6 * radius * np.sin(yaw)))
    cv2.line(image, (u, v), tip, TARGET, width, cv2.LINE_AA)


def legend(items, width: int) -> np.ndarray:
    """A white strip ``width`` pixels wide with a swatch and a label for each (kind, colour,
    label) of ``items``, wrapped onto as many rows as they need. Kinds: "dot", "ring",
    "line", "arrow", "square", "wall", "tick", "text" (no swatch)."""
    rows, row, used = [], [], 8
    for kind, colour, label in items:
        size = (0 if kind == "text" else 26) + cv2.getTextSize(label, FONT, 0.4, 1)[0][0] + 16
        if row and used + size > width:
            rows.append(row)
            row, used = [], 8
        row.append((kind, colour, label, used))
        used += size
    rows.append(row)
    strip = np.full((20 * len(rows) + 6, width, 3), 255, np.uint8)
    for r, entries in enumerate(rows):
        y = 14 + 20 * r
        for kind, colour, label, x in entries:
            if kind == "dot":
                cv2.circle(strip, (x + 9, y - 4), 5, colour, -1, cv2.LINE_AA)
            elif kind == "ring":
                draw_target(strip, (x + 9, y - 4), 0.0, 5)
            elif kind in ("line", "arrow"):
                if kind == "arrow":
                    cv2.arrowedLine(strip, (x, y - 4), (x + 20, y - 4), colour, 2, cv2.LINE_AA, tipLength=0.4)
                else:
                    cv2.line(strip, (x, y - 4), (x + 20, y - 4), colour, 3, cv2.LINE_AA)
            elif kind == "square":
                cv2.rectangle(strip, (x + 3, y - 11), (x + 17, y + 3), colour, -1)
            elif kind == "wall":
                cv2.line(strip, (x + 10, y - 12), (x + 10, y + 4), colour, 3)
            elif kind == "tick":
                cv2.line(strip, (x + 6, y - 4), (x + 16, y - 4), colour, 1)
            offset = 0 if kind == "text" else 26
            cv2.putText(strip, label, (x + offset, y), FONT, 0.4, TEXT, 1, cv2.LINE_AA)
    return strip


#: The legend entries of the map :func:`top_down_map` draws.
MAP_LEGEND = (("square", FREE, "kept cell"), ("line", MOVE, "move between cells"),
              ("wall", WALL, "wall (no move)"), ("tick", TEXT, "forward allowed"))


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


def _sheet_states(grid: GridFile, rows: int) -> list[int]:
    """The states the contact sheet shows: ``rows`` of them, evenly spread over the file."""
    n = grid.num_states
    return [int(s) for s in np.unique(np.linspace(0, n - 1, min(rows, n)).round().astype(int))]


def label_colour(ids: np.ndarray) -> np.ndarray:
    """(..., 3) uint8 BGR: a distinct, saturated colour per label id (golden-ratio hues)."""
    ids = np.asarray(ids, dtype=np.int64)
    hue = ((ids * 0.618033988749895) % 1.0 * 180).astype(np.uint8)
    value = (200 + 55 * (ids % 2)).astype(np.uint8)
    hsv = np.stack([hue, np.full_like(hue, 210), value], axis=-1).reshape(-1, 1, 3)
    return cv2.cvtColor(hsv, cv2.COLOR_HSV2BGR).reshape(ids.shape + (3,))


def _tinted(view, ids):
    """A BGR view tinted by its label map (same size), the background (id 0) left as it is."""
    tint = 0.45 * view + 0.55 * label_colour(ids)
    return np.where(ids[..., None] > 0, tint, view).astype(np.uint8)


def _label_legend(grid, overlay, shown_ids):
    """Legend entries naming the ids the sheet shows, the most common first."""
    if overlay == "none" or not shown_ids:
        return ()
    names = grid.labels.class_name if overlay == "class" else grid.labels.instance_name
    common = sorted(shown_ids, key=lambda i: -shown_ids[i])
    entries = [("square", tuple(int(c) for c in label_colour(np.array(i))), names[i]) for i in common[:LEGEND_LABELS]]
    more = len(common) - LEGEND_LABELS
    return (("text", TEXT, f"{overlay} overlay:"), *entries,
            *((("text", TEXT, f"and {more} more"),) if more > 0 else ()))


def _contact_sheet(grid: GridFile, states, columns: int, tile: int, overlay: str = "none"):
    """The views of ``states`` (up to ``columns`` each), a row a state, numbered as on the map,
    and {label id: pixels} of the overlay's ids shown (background left out)."""
    k = grid.num_views
    columns = min(columns, k)
    h, w = grid.image_size
    tile_h = max(1, round(tile * h / w))
    label_h = 18
    sheet = np.full((len(states) * (tile_h + label_h), columns * (tile + 4), 3), 255, dtype=np.uint8)
    valid = grid.valid()
    shown = {}
    for row, state in enumerate(states):
        views = grid.views(state)
        ids = grid.segmentation(state)[0 if overlay == "instance" else 1] if overlay != "none" else None
        y = row * (tile_h + label_h)
        c = grid.cell[state]
        facing = ("+x", "+y", "-x", "-y")[int(grid.rotation[state]) % 4]
        cv2.putText(sheet, f"{row + 1}: state {state}, cell ({c[0]}, {c[1]}), rotation {grid.rotation[state]} "
                           f"(faces {facing})", (2, y + 13), FONT, 0.4, TEXT, 1, cv2.LINE_AA)
        for col in range(columns):
            x = col * (tile + 4)
            view = cv2.resize(views[col], (tile, tile_h), interpolation=cv2.INTER_AREA)
            view = cv2.cvtColor(view, cv2.COLOR_RGB2BGR)
            if ids is not None:
                small = cv2.resize(ids[col], (tile, tile_h), interpolation=cv2.INTER_NEAREST)
                view = _tinted(view, small)
                for i, count in zip(*np.unique(small[small > 0], return_counts=True)):
                    shown[int(i)] = shown.get(int(i), 0) + int(count)
            if not valid[state, col]:
                view = (view * 0.3 + 170).astype(np.uint8)
                cv2.line(view, (0, 0), (tile - 1, tile_h - 1), WALL, 2)
                cv2.line(view, (tile - 1, 0), (0, tile_h - 1), WALL, 2)
            sheet[y + label_h:y + label_h + tile_h, x:x + tile] = view
    return sheet, shown
