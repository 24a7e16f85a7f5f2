"""Bytes that reading a grid file over HTTP transfers, against the file's size.

    python tools/bench_http.py [FILE.h5]    # default: data/kitchen.h5 (gridnav data renders it)

Serves the file from a web server on the loopback interface (range requests, as any static
file server) and counts the body bytes each reader receives: `gridnav info` (the summary),
`gridnav preview` (map and contact sheet), and opening the file plus one `GridFile.views`
call, with the bytes of the call itself beside them.
"""

import sys
import tempfile
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT / "tests"))

from http_server import serving  # noqa: E402  (the tests' loopback server)


def main():
    import shutil

    from gridnav.data.dataset import GridFile
    from gridnav.data.preview import render_preview
    from gridnav.data.remote import HTTPFile
    from gridnav.data.summary import summary

    path = Path(sys.argv[1]) if len(sys.argv) > 1 else ROOT / "data" / "kitchen.h5"
    if not path.is_file():
        sys.exit(f"{path}: no such file (run `gridnav data` first, or name a grid file)")
    size = path.stat().st_size
    with tempfile.TemporaryDirectory() as folder, serving(folder) as server:
        shutil.copy(path, Path(folder) / path.name)
        url = f"{server.url}/{path.name}"
        rows = []

        def measure(what, action):
            server.sent, server.requests = 0, 0
            action()
            rows.append((what, server.sent, server.requests))

        measure("gridnav info", lambda: summary(url))
        measure("gridnav preview", lambda: render_preview(url))
        state = {}

        def one_view():
            with GridFile(url) as grid:
                before = grid.transferred_bytes
                grid.views(grid.num_states // 2)
                state["call"] = grid.transferred_bytes - before

        measure("open + GridFile.views(state)", one_view)
        print(f"file: {path} ({size / 2**20:.1f} MiB), block {HTTPFile.__init__.__kwdefaults__['block_size'] // 1024} "
              f"KiB per range request")
        print(f"{'reader':<32}{'bytes':>12}{'of the file':>13}{'requests':>10}")
        for what, sent, requests in rows:
            print(f"{what:<32}{sent:>12,}{100 * sent / size:>12.2f}%{requests:>10}")
        print(f"{'  the views call alone':<32}{state['call']:>12,}{100 * state['call'] / size:>12.2f}%")


if __name__ == "__main__":
    main()
