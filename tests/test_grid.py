import numpy as np
import pytest
from scipy.sparse.csgraph import shortest_path as scipy_shortest_path

from gridnav.data.grid import build_grid, iter_shortest_paths, nominal_poses, shortest_paths, transition_matrix
from gridnav.data.schema import BACKWARD, FORWARD, TURN_LEFT, TURN_RIGHT
from gridnav.errors import GridnavError

# Two cells along x: (0, 0) and (1, 0); state = 4 * cell + rotation, rotation 0 faces +x.
# Worked by hand: e.g. from (0,0) facing +x to (1,0) facing -x is forward, turn, turn = 3.
TWO_CELLS_NEXT = np.array([
    # fwd bwd left right
    [4, -1, 1, 3],   # 0: (0,0) r0: forward to (1,0); backward hits the wall at x = -1
    [-1, -1, 2, 0],  # 1: (0,0) r1 faces +y: nothing there
    [-1, 6, 3, 1],   # 2: (0,0) r2 faces -x: backward goes +x to (1,0) r2
    [-1, -1, 0, 2],  # 3
    [-1, 0, 5, 7],   # 4: (1,0) r0
    [-1, -1, 6, 4],  # 5
    [2, -1, 7, 5],   # 6: (1,0) r2: forward goes -x to (0,0) r2
    [-1, -1, 4, 6],  # 7
])
TWO_CELLS_DIST = np.array([
    [0, 1, 2, 1, 1, 2, 3, 2],
    [1, 0, 1, 2, 2, 3, 2, 3],
    [2, 1, 0, 1, 3, 2, 1, 2],
    [1, 2, 1, 0, 2, 3, 2, 3],
    [1, 2, 3, 2, 0, 1, 2, 1],
    [2, 3, 2, 3, 1, 0, 1, 2],
    [3, 2, 1, 2, 2, 1, 0, 1],
    [2, 3, 2, 3, 1, 2, 1, 0],
])


def test_two_cells_by_hand():
    graph = build_grid(np.array([[True], [True]]))
    np.testing.assert_array_equal(graph.cell, [[0, 0]] * 4 + [[1, 0]] * 4)
    np.testing.assert_array_equal(graph.rotation, [0, 1, 2, 3] * 2)
    np.testing.assert_array_equal(graph.next_state, TWO_CELLS_NEXT)
    np.testing.assert_array_equal(shortest_paths(graph.cell, graph.rotation, graph.next_state), TWO_CELLS_DIST)


def test_wall_blocks_both_directions_and_splits_the_grid():
    free = np.array([[True, True, True]])  # three cells along y
    graph = build_grid(free, blocked=[(0, 1, 0, 2)])
    # the wall leaves {(0,0), (0,1)} and {(0,2)}: the larger part is kept
    np.testing.assert_array_equal(np.unique(graph.cell, axis=0), [[0, 0], [0, 1]])
    assert graph.dropped_cells == 1
    at_01_facing_y = np.flatnonzero((graph.cell == [0, 1]).all(1) & (graph.rotation == 1))[0]
    assert graph.next_state[at_01_facing_y, FORWARD] == -1
    graph = build_grid(free, blocked=[(0, 1, 0, 2)], seed=(0, 2))
    np.testing.assert_array_equal(np.unique(graph.cell, axis=0), [[0, 2]])
    assert (graph.next_state[:, [FORWARD, BACKWARD]] == -1).all()


def test_largest_component_is_kept():
    free = np.zeros((5, 5), dtype=bool)
    free[0, 0] = True           # a lone cell
    free[2:5, 3] = True         # a corridor of three
    graph = build_grid(free)
    np.testing.assert_array_equal(np.unique(graph.cell, axis=0), [[2, 3], [3, 3], [4, 3]])
    expected = free.copy()
    expected[0, 0] = False
    np.testing.assert_array_equal(graph.free_mask(), expected)


def test_turns_and_moves_are_consistent():
    rng = np.random.default_rng(1)
    graph = build_grid(rng.random((9, 7)) > 0.3)
    nxt, s = graph.next_state, np.arange(graph.num_states)
    np.testing.assert_array_equal(nxt[nxt[:, TURN_LEFT], TURN_RIGHT], s)
    ok = nxt[:, FORWARD] >= 0
    np.testing.assert_array_equal(nxt[nxt[ok, FORWARD], BACKWARD], s[ok])


@pytest.mark.parametrize("seed", range(4))
def test_shortest_paths_match_a_reference_search(seed):
    rng = np.random.default_rng(seed)
    free = rng.random((11, 9)) > 0.25
    walls = []
    for _ in range(25):
        i, j = rng.integers(0, 8, 2)
        walls.append((i, j, i + 1, j) if rng.random() < 0.5 else (i, j, i, j + 1))
    graph = build_grid(free, blocked=walls)
    reference = scipy_shortest_path(transition_matrix(graph.next_state), method="D", unweighted=True)
    reference[np.isinf(reference)] = -1
    distance = shortest_paths(graph.cell, graph.rotation, graph.next_state)
    assert distance.dtype == np.int16
    np.testing.assert_array_equal(distance, reference.astype(int))
    # the same graph with its states shuffled: the result follows the shuffle
    perm = rng.permutation(graph.num_states)
    inverse = np.argsort(perm)
    nxt = graph.next_state[perm]
    nxt = np.where(nxt >= 0, inverse[np.maximum(nxt, 0)], -1)
    np.testing.assert_array_equal(shortest_paths(graph.cell[perm], graph.rotation[perm], nxt),
                                  distance[np.ix_(perm, perm)])


def test_a_graph_without_grid_symmetry_is_searched_directly():
    # a one-way door: forward from state 0 allowed, backward from its target blocked
    nxt = TWO_CELLS_NEXT.copy()
    nxt[4, BACKWARD] = -1
    cell = np.repeat([[0, 0], [1, 0]], 4, axis=0)
    rotation = np.tile(np.arange(4), 2)
    distance = shortest_paths(cell, rotation, nxt)
    reference = scipy_shortest_path(transition_matrix(nxt), method="D", unweighted=True)
    reference[np.isinf(reference)] = -1
    np.testing.assert_array_equal(distance, reference.astype(int))
    assert distance[4, 0] == 5  # turn round, forward along -x at r2, turn round again


def test_row_blocks_cover_every_state_once():
    graph = build_grid(np.ones((6, 6), dtype=bool))
    seen = np.concatenate([states for states, _ in iter_shortest_paths(graph.cell, graph.rotation,
                                                                        graph.next_state, block=20)])
    np.testing.assert_array_equal(np.sort(seen), np.arange(graph.num_states))


def test_bad_masks():
    with pytest.raises(GridnavError, match="no free cell"):
        build_grid(np.zeros((3, 3), dtype=bool))
    with pytest.raises(GridnavError, match="2-D"):
        build_grid(np.ones(4, dtype=bool))
    with pytest.raises(GridnavError, match="not a free cell"):
        build_grid(L_ROOM_FREE, seed=(1, 1))
    with pytest.raises(GridnavError, match="adjacent"):
        build_grid(L_ROOM_FREE, blocked=[(0, 0, 2, 0)])


L_ROOM_FREE = np.array([[1, 1], [1, 0]], dtype=bool)


def test_nominal_poses():
    pose = nominal_poses(np.array([[0, 0], [2, 1]]), np.array([0, 3]), 0.25, origin=(1.0, 2.0))
    np.testing.assert_allclose(pose, [[1.0, 2.0, 0.0], [1.5, 2.25, 1.5 * np.pi]], rtol=1e-6)



def test_central_state_is_the_closest_on_average():
    from gridnav.data.grid import central_state

    # a path 0 - 1 - 2 - 3 - 4: state 2 is closest on average; -1 (unreachable) counts as far
    line = np.abs(np.subtract.outer(np.arange(5), np.arange(5)))
    assert central_state(line) == 2
    line[0, 2] = -1  # state 0 cannot reach 2: 1 and 3 are now as central, the first wins
    assert central_state(line) == 1
