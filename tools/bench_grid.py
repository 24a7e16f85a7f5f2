"""Time the grid core on a square room: build the states, then all-pairs shortest paths.

gridnav's search (on the axis graph, see gridnav.data.grid.iter_shortest_paths) is compared in
the same run with two baselines over the state graph: gridnav's own breadth-first search
(``bfs_levels``) and scipy's ``shortest_path(method="D", unweighted=True)``. On large
grids the baselines run on ``--baseline-sources`` sources and are scaled to all N (marked ~).

    python tools/bench_grid.py [--size 100] [--obstacles 0.15]
"""

import argparse
import time

import numpy as np
from scipy.sparse.csgraph import shortest_path as scipy_shortest_path

from gridnav.data.grid import bfs_levels, build_grid, shortest_paths, transition_matrix


def main():
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--size", type=int, default=100, help="the mask is SIZE x SIZE cells")
    parser.add_argument("--obstacles", type=float, default=0.0, help="fraction of cells occupied at random")
    parser.add_argument("--baseline-sources", type=int, default=400)
    parser.add_argument("--seed", type=int, default=0)
    args = parser.parse_args()
    rng = np.random.default_rng(args.seed)
    free = rng.random((args.size, args.size)) >= args.obstacles

    start = time.perf_counter()
    graph = build_grid(free)
    build_s = time.perf_counter() - start
    n = graph.num_states
    start = time.perf_counter()
    distance = shortest_paths(graph.cell, graph.rotation, graph.next_state)
    ours_s = time.perf_counter() - start

    matrix = transition_matrix(graph.next_state)
    sources = np.arange(min(n, args.baseline_sources))
    scale = n / len(sources)
    mark = "~" if scale > 1 else " "
    start = time.perf_counter()
    direct = bfs_levels(matrix, sources, n)
    direct_s = (time.perf_counter() - start) * scale
    start = time.perf_counter()
    dijkstra = scipy_shortest_path(matrix, method="D", unweighted=True, indices=sources)
    dijkstra_s = (time.perf_counter() - start) * scale
    dijkstra[np.isinf(dijkstra)] = -1
    assert (direct == distance[sources]).all() and (dijkstra.astype(int) == distance[sources]).all()

    print(f"{args.size}x{args.size} mask, {args.obstacles:.0%} obstacles: {len(np.unique(graph.cell, axis=0))} cells, "
          f"{n} states, distances {distance.dtype} {distance.nbytes / 2**20:.0f} MiB")
    print(f"  build_grid (states, moves, connected part)   {build_s:8.2f} s")
    print(f"  shortest paths, gridnav (axis graph)         {ours_s:8.2f} s")
    print(f"  shortest paths, BFS on the state graph      {mark}{direct_s:8.2f} s   ({direct_s / ours_s:.1f}x slower)")
    slower = dijkstra_s / ours_s
    print(f"  shortest paths, scipy Dijkstra, unweighted  {mark}{dijkstra_s:8.2f} s   ({slower:.1f}x slower)")


if __name__ == "__main__":
    main()
