"""The grid core: states, the move graph and all-pairs shortest paths from a free-cell mask.

A *cell* ``(i, j)`` is the square at world ``x = origin_x + i·α``, ``y = origin_y + j·α`` for
grid step α. A *state* is a cell and a rotation ``r`` in 0..3 (0 faces +x, each step a
quarter turn counter-clockwise), so every kept cell has four states, numbered
``4·cell_index + r`` with cells in lexicographic ``(i, j)`` order.

Moves follow :data:`gridnav.data.schema.ACTION_NAMES`: forward and backward move one cell along
the heading and keep the rotation; they are blocked (``-1``) when the destination is not a
free cell or the wall between the two cells is listed in ``blocked``. Turns always succeed.
"""

from dataclasses import dataclass

import numpy as np
import scipy.sparse as sp
from scipy.sparse.csgraph import breadth_first_order, connected_components

from gridnav.data.schema import BACKWARD, FORWARD, HEADINGS, NONE, NUM_ROTATIONS, TURN_LEFT, TURN_RIGHT, distance_dtype
from gridnav.errors import GridnavError


@dataclass
class GridGraph:
    """The states and moves of one grid environment.

    cell : (N, 2) int32, grid indices ``(i, j)`` of each state's cell
    rotation : (N,) uint8, in 0..3
    next_state : (N, 4) int32, the state each action leads to, -1 where a move is blocked
    mask_shape : the shape ``(nx, ny)`` of the mask the grid was built from
    dropped_cells : free cells left out because they are not connected to the kept part
    """

    cell: np.ndarray
    rotation: np.ndarray
    next_state: np.ndarray
    mask_shape: tuple[int, int]
    dropped_cells: int = 0

    @property
    def num_states(self) -> int:
        return len(self.next_state)

    def free_mask(self) -> np.ndarray:
        """(nx, ny) bool: the kept cells."""
        mask = np.zeros(self.mask_shape, dtype=bool)
        mask[self.cell[:, 0], self.cell[:, 1]] = True
        return mask


def build_grid(free, *, blocked=None, seed=None) -> GridGraph:
    """Build the state graph of the connected part of a free-cell mask.

    free : (nx, ny) bool, ``free[i, j]`` is True when the robot can occupy cell ``(i, j)``
    blocked : (M, 4) int, optional walls ``(i0, j0, i1, j1)`` between two adjacent free
        cells: moves between them are blocked in both directions
    seed : ``(i, j)``, optional: keep the part connected to this cell; by default the
        largest connected part (the first in cell order on a tie)
    """
    free = np.asarray(free, dtype=bool)
    if free.ndim != 2:
        raise GridnavError(f"the free-cell mask must be 2-D (nx, ny), got shape {free.shape}")
    cells = np.argwhere(free)
    if len(cells) == 0:
        raise GridnavError("the free-cell mask has no free cell: there is nowhere to put the robot")
    index = np.full(free.shape, NONE, dtype=np.int64)
    index[cells[:, 0], cells[:, 1]] = np.arange(len(cells))

    n_states = len(cells) * NUM_ROTATIONS
    state = np.arange(n_states)
    c, r = np.divmod(state, NUM_ROTATIONS)
    next_state = np.full((n_states, 4), NONE, dtype=np.int64)
    next_state[:, TURN_LEFT] = c * NUM_ROTATIONS + (r + 1) % NUM_ROTATIONS
    next_state[:, TURN_RIGHT] = c * NUM_ROTATIONS + (r - 1) % NUM_ROTATIONS
    walls = _wall_keys(blocked, index, len(cells))
    for action, sign in ((FORWARD, 1), (BACKWARD, -1)):
        target = cells[c] + sign * HEADINGS[r]
        inside = np.all((target >= 0) & (target < free.shape), axis=1)
        target_cell = np.full(n_states, NONE, dtype=np.int64)
        target_cell[inside] = index[target[inside, 0], target[inside, 1]]
        ok = target_cell >= 0
        if walls.size:
            keys = np.minimum(c, target_cell) * len(cells) + np.maximum(c, target_cell)
            ok &= ~np.isin(keys, walls)
        next_state[ok, action] = target_cell[ok] * NUM_ROTATIONS + r[ok]

    keep_cell = _connected_part(next_state, cells, index, seed)
    kept = np.flatnonzero(np.repeat(keep_cell, NUM_ROTATIONS))
    renumber = np.full(n_states, NONE, dtype=np.int64)
    renumber[kept] = np.arange(len(kept))
    kept_next = next_state[kept]
    kept_next = np.where(kept_next >= 0, renumber[np.maximum(kept_next, 0)], NONE)
    return GridGraph(
        cell=cells[keep_cell].repeat(NUM_ROTATIONS, axis=0).astype(np.int32),
        rotation=np.tile(np.arange(NUM_ROTATIONS, dtype=np.uint8), int(keep_cell.sum())),
        next_state=kept_next.astype(np.int32),
        mask_shape=tuple(int(n) for n in free.shape),
        dropped_cells=int(len(cells) - keep_cell.sum()),
    )


def _wall_keys(blocked, index: np.ndarray, n_cells: int) -> np.ndarray:
    """Unordered cell-index pairs ``min·C + max`` of the blocked walls."""
    if blocked is None or len(blocked) == 0:
        return np.empty(0, dtype=np.int64)
    blocked = np.asarray(blocked, dtype=np.int64)
    if blocked.ndim != 2 or blocked.shape[1] != 4:
        raise GridnavError(f"blocked walls must be rows (i0, j0, i1, j1), got shape {blocked.shape}")
    a, b = blocked[:, :2], blocked[:, 2:]
    bad = np.abs(a - b).sum(axis=1) != 1
    if bad.any():
        raise GridnavError(f"blocked wall {blocked[bad][0].tolist()} does not join two adjacent cells")
    inside = np.all((blocked >= 0) & (blocked < np.tile(index.shape, 2)), axis=1)
    a, b = a[inside], b[inside]
    ia, ib = index[a[:, 0], a[:, 1]], index[b[:, 0], b[:, 1]]
    both = (ia >= 0) & (ib >= 0)  # a wall beside an occupied cell changes nothing
    ia, ib = ia[both], ib[both]
    return np.unique(np.minimum(ia, ib) * n_cells + np.maximum(ia, ib))


def _connected_part(next_state, cells, index, seed) -> np.ndarray:
    """(C,) bool: the cells of the strongly connected part to keep."""
    _, labels = connected_components(transition_matrix(next_state), directed=True, connection="strong")
    cell_label = labels[::NUM_ROTATIONS]  # the four rotations of a cell are always together
    if seed is None:
        counts = np.bincount(cell_label)
        label = int(np.argmax(counts))
    else:
        i, j = (int(v) for v in seed)
        if not (0 <= i < index.shape[0] and 0 <= j < index.shape[1]) or index[i, j] < 0:
            raise GridnavError(f"the seed cell ({i}, {j}) is not a free cell of the mask")
        label = cell_label[index[i, j]]
    return cell_label == label


def transition_matrix(next_state: np.ndarray) -> sp.csr_matrix:
    """(N, N) sparse adjacency with an edge s → t for every allowed move."""
    next_state = np.asarray(next_state)
    n = len(next_state)
    ok = next_state >= 0
    rows = np.broadcast_to(np.arange(n)[:, None], next_state.shape)[ok]
    cols = next_state[ok]
    return sp.csr_matrix((np.ones(len(rows), dtype=np.int8), (rows, cols)), shape=(n, n))


def shortest_paths(cell, rotation, next_state, block: int = 128) -> np.ndarray:
    """(N, N) least number of actions from state i to state j; -1 if unreachable.

    int16 when every distance fits (always, in practice), else int32. See
    :func:`iter_shortest_paths` for the method.
    """
    n = len(next_state)
    out = np.empty((n, n), dtype=np.int16)
    for states, rows in iter_shortest_paths(cell, rotation, next_state, block=block):
        if rows.max(initial=0) > np.iinfo(out.dtype).max:
            out = out.astype(np.int32)
        out[states] = rows
    return out


def iter_shortest_paths(cell, rotation, next_state, block: int = 128):
    """Yield ``(states, rows)``: the all-pairs distances, a block of source states at a time.

    states : (B,) int64, increasing source state indices (consecutive when the states are
        numbered ``4·cell + rotation``, as :func:`build_grid` numbers them)
    rows : (B, N) int16 (int32 if a distance needs it), breadth-first search distances over
        ``next_state``, -1 unreachable

    On a grid move graph (every cell has four rotations, turns step the rotation, moves go
    one cell along the heading, and every allowed move can be undone) the search runs on
    the *axis graph* instead: one node per cell and axis (x or y), 2 nodes a cell instead of
    4 states, 3 edges a node instead of 4. A state distance then equals the axis distance,
    except between opposite headings whose shortest path is a straight, unblocked run: there
    the robot must also turn round, 2 more actions. Any other graph is searched directly.
    """
    cell = np.asarray(cell)
    rotation = np.asarray(rotation)
    next_state = np.asarray(next_state)
    axis = _axis_graph(cell, rotation, next_state)
    if axis is None:
        graph = transition_matrix(next_state)
        for start in range(0, len(next_state), block):
            sources = np.arange(start, min(start + block, len(next_state)))
            yield sources, bfs_levels(graph, sources, len(next_state))
        return
    yield from _iter_axis_paths(rotation, *axis, block=block)


def _axis_graph(cell, rotation, next_state):
    """``(cell_id, states_of_cell, axis_next)`` when the reduction is exact, else None.

    cell_id : (N,) the cell of each state; states_of_cell : (C, 4) state of each rotation;
    axis_next : (2C, 3) next axis node by [move +heading, move -heading, turn], -1 blocked.
    """
    n = len(next_state)
    if n == 0 or n % NUM_ROTATIONS or next_state.shape != (n, 4) or rotation.max(initial=0) >= NUM_ROTATIONS:
        return None
    cells, cell_id = np.unique(cell, axis=0, return_inverse=True)
    cell_id = cell_id.reshape(-1)
    states_of_cell = np.full((len(cells), NUM_ROTATIONS), NONE, dtype=np.int64)
    states_of_cell[cell_id, rotation] = np.arange(n)
    if len(cells) * NUM_ROTATIONS != n or (states_of_cell < 0).any():
        return None
    r = rotation.astype(np.int64)
    if not (np.array_equal(next_state[:, TURN_LEFT], states_of_cell[cell_id, (r + 1) % 4])
            and np.array_equal(next_state[:, TURN_RIGHT], states_of_cell[cell_id, (r - 1) % 4])):
        return None
    for action, sign in ((FORWARD, 1), (BACKWARD, -1)):
        target = next_state[:, action]
        ok = target >= 0
        if not np.array_equal(cell[target[ok]] - cell[ok], sign * HEADINGS[r[ok]]) or \
                not np.array_equal(rotation[target[ok]], rotation[ok]):
            return None
        undo = next_state[target[ok], BACKWARD if action == FORWARD else FORWARD]
        if not np.array_equal(undo, np.flatnonzero(ok)):
            return None
    # forward at r is the same move as backward at r + 2
    opposite = states_of_cell[cell_id, (r + 2) % 4]
    fwd, bwd_opp = next_state[:, FORWARD], next_state[opposite, BACKWARD]
    if not np.array_equal(fwd >= 0, bwd_opp >= 0) or \
            not np.array_equal(cell_id[fwd[fwd >= 0]], cell_id[bwd_opp[bwd_opp >= 0]]):
        return None
    axis_next = np.full((2 * len(cells), 3), NONE, dtype=np.int64)
    for a in (0, 1):
        source = states_of_cell[:, a]
        for column, action in ((0, FORWARD), (1, BACKWARD)):
            target = next_state[source, action]
            axis_next[a::2, column] = np.where(target >= 0, 2 * cell_id[target] + a, NONE)
    axis_next[:, 2] = np.arange(2 * len(cells)) ^ 1
    return cell_id, states_of_cell, axis_next


class _AxisSearch:
    """Rows of the state distances from breadth-first searches on the axis graph."""

    def __init__(self, rotation, cell_id, states_of_cell, axis_next):
        self.n = len(rotation)
        self.n_cells = len(states_of_cell)
        self.states_of_cell = states_of_cell
        self.graph = transition_matrix(axis_next)
        self.canonical = np.array_equal(states_of_cell.ravel(), np.arange(self.n))
        self.column = 2 * cell_id + rotation % 2  # the axis node of each target state
        self.turn_round = [_straight_runs(axis_next, self.n_cells, a) for a in (0, 1)]

    def rows(self, c0: int, c1: int):
        """``(states, rows)`` of the states of cells ``c0 .. c1 - 1``, states increasing."""
        n, block_cells = self.n, np.arange(c0, c1)
        axis_rows = bfs_levels(self.graph, np.stack([2 * block_cells, 2 * block_cells + 1], 1).ravel(),
                                2 * self.n_cells)
        # state (c, r) takes the axis row (c, r % 2), and each column the axis node of its state
        if self.canonical:  # columns 4c + r <- axis nodes 2c + r % 2: a tile, cheaper than a gather
            axis_rows = np.tile(axis_rows.reshape(-1, self.n_cells, 2), (1, 1, 2)).reshape(-1, n)
        else:
            axis_rows = axis_rows[:, self.column]
        rows = axis_rows.reshape(len(block_cells), 2, n)[:, [0, 1, 0, 1]].reshape(-1, n)
        for a, (src, dst) in enumerate(self.turn_round):
            pick = (src >= c0) & (src < c1)
            for r in (a, a + 2):
                i = (src[pick] - c0) * NUM_ROTATIONS + r
                j = self.states_of_cell[dst[pick], (r + 2) % 4]
                rows[i, j] += 2
        states = self.states_of_cell[block_cells].ravel()
        if not self.canonical:
            order = np.argsort(states)
            states, rows = states[order], rows[order]
        return states, rows.astype(distance_dtype(int(rows.max(initial=0))))


def _iter_axis_paths(rotation, cell_id, states_of_cell, axis_next, block):
    search = _AxisSearch(rotation, cell_id, states_of_cell, axis_next)
    step = max(1, block // NUM_ROTATIONS)
    for c0 in range(0, search.n_cells, step):
        yield search.rows(c0, min(c0 + step, search.n_cells))


def _straight_runs(axis_next, n_cells, a):
    """All pairs of cells ``(src, dst)`` joined by a straight unblocked run along axis a."""
    moves = axis_next[a::2, 0]
    ok = moves >= 0
    run = sp.csr_matrix((np.ones(int(ok.sum())), (np.flatnonzero(ok), moves[ok] // 2)), shape=(n_cells, n_cells))
    _, label = connected_components(run, directed=False)
    order = np.argsort(label, kind="stable")
    size = np.bincount(label)
    start = np.concatenate([[0], np.cumsum(size)[:-1]])
    # for each cell, pair it with every cell of its run
    run_of = label[order]
    src = np.repeat(order, size[run_of])
    offset = np.arange(len(src)) - np.repeat(np.cumsum(size[run_of]) - size[run_of], size[run_of])
    dst = order[np.repeat(start[run_of], size[run_of]) + offset]
    return src, dst


def bfs_levels(graph: sp.csr_matrix, sources: np.ndarray, n: int) -> np.ndarray:
    """(S, N) int32 BFS depths for a block of sources, -1 where unreachable.

    scipy's breadth_first_order gives each source's visiting order and predecessors; the
    depths follow from them without a Python loop over states. In BFS order the parents'
    positions never decrease, so each level ends at the last node whose parent lies in the
    previous level: one ``searchsorted`` per level finds the level ends of all sources at once.
    """
    position = np.empty(n, dtype=np.int64)
    orders, keys, offsets = [], [], [0]
    for row, s in enumerate(sources):
        order, pred = breadth_first_order(graph, int(s), directed=True, return_predecessors=True)
        position[order] = np.arange(offsets[-1], offsets[-1] + len(order))
        # Doubled parent positions, the root at 2·start − 1: sorted across the whole block,
        # and a level-end query of one source never reaches into the next source's nodes.
        key = np.empty(len(order), dtype=np.int64)
        key[0] = 2 * offsets[-1] - 1
        key[1:] = 2 * position[pred[order[1:]]]
        orders.append(order + row * n)
        keys.append(key)
        offsets.append(offsets[-1] + len(order))
    flat_index = np.concatenate(orders)
    key = np.concatenate(keys)
    offsets = np.array(offsets)
    starts, ends = offsets[:-1], offsets[1:]
    level_start = np.zeros(len(key) + 1, dtype=np.int32)
    last = starts.copy()  # the last position of the current level, per source
    active = ends - starts > 1
    while active.any():
        level_start[last[active] + 1] += 1
        last[active] = np.searchsorted(key, 2 * last[active], side="right") - 1
        active[active] = last[active] < ends[active] - 1
    level = np.cumsum(level_start[:-1], dtype=np.int32)
    level -= np.repeat(level[starts], ends - starts)
    depth = np.full(len(sources) * n, NONE, dtype=np.int32)
    depth[flat_index] = level
    return depth.reshape(len(sources), n)


def central_state(shortest_path: np.ndarray) -> int:
    """The state with the smallest mean shortest-path distance from every state (a state that
    cannot reach it counts as 10**6 actions away): the most central target of a grid."""
    distance = np.where(np.asarray(shortest_path) < 0, 10**6, shortest_path).astype(np.float64)
    return int(np.argmin(distance.mean(axis=0)))


def nominal_poses(cell: np.ndarray, rotation: np.ndarray, grid_step: float, origin=(0.0, 0.0)) -> np.ndarray:
    """(N, 3) float32 world ``x, y`` (metres) and yaw (radians, in [0, 2π)) of each state."""
    pose = np.empty((len(cell), 3), dtype=np.float64)
    pose[:, :2] = np.asarray(origin, dtype=np.float64) + np.asarray(cell, dtype=np.float64) * grid_step
    pose[:, 2] = np.asarray(rotation, dtype=np.float64) * (np.pi / 2)
    return pose.astype(np.float32)
