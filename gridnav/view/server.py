"""``gridnav view``: one or several grid files in the browser, read lazily.

A small JSON/HTTP API over :class:`gridnav.data.dataset.GridFile` (the standard library's
``ThreadingHTTPServer``) and one page (``page/``: plain HTML, JavaScript and SVG, no build
step) that draws the top-down map and asks for what the user clicks. A file is opened once:
its metadata and move graph are in memory from the start (what ``GridFile`` reads on
opening); views, depth and label maps are read one state at a time, when asked for, and sent
as PNG. Over ``http(s)://`` the same calls are range requests, so a remote file opens after
reading a small share of it (``/api/files`` reports the bytes read so far).

API (every answer JSON unless it is an image; a bad request gets 400 or 404 with
``{"error": ...}``, never a traceback; only the page's own files and the given grid files'
contents can be read):

- ``/api/files``: each file's facts (name, states, views, image size, step, layers, bytes);
- ``/api/files/F/map``: the states' poses and cells, the moves between cells and the walls;
- ``/api/files/F/occupancy.png``: the file's occupancy raster, where it has one;
- ``/api/files/F/states/S``: a state's cell, heading, pose, its views' validity and poses,
  the states of its cell at the four headings;
- ``/api/files/F/states/S/views/K.png?layer=rgb|depth|instance|class``: one view;
- ``/api/files/F/path?start=S&target=T``: a shortest path of moves and its length, with the
  file's ``graph/shortest_path`` entry beside it, and every state's distance to T;
- ``/api/files/F/card``: the dataset card, provenance and checksums' status;
- ``/api/files/F/validate``: ``gridnav validate``'s verdict (reads the whole file);
- ``/api/files/F/policy?target=T&start=S``: with ``--run``, the policy's expected move at
  every cell toward T and its greedy episode from S (as ``gridnav plot-policy`` draws them).
"""

import json
import re
import threading
import urllib.parse
from collections import deque
from contextlib import contextmanager
from http import HTTPStatus
from http.server import BaseHTTPRequestHandler, ThreadingHTTPServer
from importlib import resources

import cv2
import numpy as np

from gridnav.data.dataset import GridFile
from gridnav.data.preview import cell_origin, moves_and_walls
from gridnav.data.schema import ACTION_NAMES, BACKWARD, FORWARD
from gridnav.data.transport import is_url
from gridnav.errors import GridnavError, one_line

#: The page's files: request path -> (file in ``page/``, content type). Nothing else is served from disk.
PAGE = {"/": ("index.html", "text/html; charset=utf-8"), "/view.js": ("view.js", "text/javascript; charset=utf-8"),
        "/view.css": ("view.css", "text/css; charset=utf-8")}
#: The image layers a view can be sent as, and the file dataset each needs.
LAYERS = ("rgb", "depth", "instance", "class")


class RequestError(Exception):
    """A request the API refuses: its HTTP status and a message for the page."""

    def __init__(self, status: int, message: str):
        super().__init__(message)
        self.status = status


class Dataset:
    """One grid file as the viewer serves it: opened once, its small tables kept in memory,
    its views read per request under a lock (h5py and a remote file's connection are not
    for several threads at once)."""

    def __init__(self, index: int, source):
        self.index, self.source = index, source
        self.grid = GridFile(source)
        self.lock = threading.Lock()
        grid = self.grid
        self.name = grid.env_name
        self.cell, self.rotation = grid.cell.astype(np.int64), grid.rotation.astype(np.int64)
        self.pose, self.next_state = grid.pose.astype(np.float64), grid.next_state.astype(np.int64)
        self.origin = cell_origin(grid)  # world (x, y) of cell (0, 0)'s centre
        with self.lock:
            self.valid = grid.valid()
            self.view_pose = grid.view_poses()
        self._states_of_cell = {}
        for s, c in enumerate(map(tuple, self.cell.tolist())):
            self._states_of_cell.setdefault(c, [None] * 4)[self.rotation[s]] = s
        self._validation = None

    # -- facts -------------------------------------------------------------------------------
    def facts(self) -> dict:
        grid = self.grid
        return {"index": self.index, "name": self.name, "source": str(grid.path), "remote": is_url(str(self.source)),
                "states": grid.num_states, "cells": len(self._states_of_cell), "views": grid.num_views,
                "image_size": list(grid.image_size), "grid_step_m": grid.grid_step_m, "source_kind": grid.source,
                "layers": [name for name in LAYERS if self._has(name)], "occupancy": grid.occupancy is not None,
                "noise": {"model": grid.noise.model, "ratio": grid.noise.ratio},
                "size_bytes": grid.size_bytes, "transferred_bytes": grid.transferred_bytes,
                "actions": list(ACTION_NAMES)}

    def _has(self, layer: str) -> bool:
        return {"rgb": True, "depth": self.grid.depth is not None,
                "instance": self.grid.instance is not None, "class": self.grid.classes is not None}[layer]

    def map(self) -> dict:
        """The map in world metres: each state's nominal pose, each cell's centre, the moves
        that join cells and the walls between neighbouring cells that no move joins."""
        step = float(self.grid.grid_step_m)
        centres = {c: self.centre(c).tolist() for c in self._states_of_cell}
        joined, between = moves_and_walls(self.cell, self.next_state)
        walls = []
        for a, b in between:  # the wall is the cells' shared side
            mid = (np.array(centres[a]) + np.array(centres[b])) / 2
            half = np.array([0.0, step / 2]) if b[0] != a[0] else np.array([step / 2, 0.0])
            walls.append([*(mid - half).tolist(), *(mid + half).tolist()])
        occupancy = self.grid.occupancy
        return {"grid_step_m": step, "states": [[*p[:2], int(r)] for p, r in zip(self.pose.tolist(), self.rotation)],
                "state_cell": [list(c) for c in self.cell.tolist()],
                "cells": [[*c, *centres[c]] for c in self._states_of_cell],
                "links": [[*centres[a], *centres[b]] for a, b in sorted(joined)], "walls": walls,
                "blocked": [[int(v < 0) for v in row[[FORWARD, BACKWARD]]] for row in self.next_state],
                "occupancy": None if occupancy is None else {
                    "origin": list(occupancy.origin), "resolution": occupancy.resolution,
                    "rows": int(occupancy.raster.shape[0]), "cols": int(occupancy.raster.shape[1])}}

    def centre(self, cell) -> np.ndarray:
        """World (x, y) of a cell's centre."""
        return self.origin + np.asarray(cell, np.float64) * float(self.grid.grid_step_m)

    # -- one state ---------------------------------------------------------------------------
    def state_index(self, text: str) -> int:
        n = self.grid.num_states
        if not re.fullmatch(r"\d+", text or "") or int(text) >= n:
            raise RequestError(HTTPStatus.NOT_FOUND, f"{self.name}: no state {text!r}; the states are 0..{n - 1}")
        return int(text)

    def state(self, s: int) -> dict:
        valid = self.valid[s]
        c = tuple(self.cell[s].tolist())
        return {"state": s, "cell": list(c), "rotation": int(self.rotation[s]), "pose": self.pose[s].tolist(),
                "valid": [bool(v) for v in valid],
                "view_poses": [self.view_pose[s, k].tolist() if valid[k] else None for k in range(len(valid))],
                "headings": self._states_of_cell[c], "next_state": self.next_state[s].tolist()}

    def view_png(self, s: int, k_text: str, layer: str) -> bytes:
        k_max = self.grid.num_views
        if not re.fullmatch(r"\d+", k_text or "") or int(k_text) >= k_max:
            raise RequestError(HTTPStatus.NOT_FOUND,
                               f"{self.name}: no view {k_text!r}; a state has views 0..{k_max - 1}")
        k = int(k_text)
        if not self.valid[s, k]:
            raise RequestError(HTTPStatus.NOT_FOUND, f"{self.name}: state {s} has no view {k} (observations/valid)")
        if layer not in LAYERS:
            raise RequestError(HTTPStatus.BAD_REQUEST, f"layer {layer!r}: choose {', '.join(LAYERS)}")
        if not self._has(layer):
            raise RequestError(HTTPStatus.NOT_FOUND, f"{self.name}: the file has no {layer} layer "
                                                     f"(it has {', '.join(n for n in LAYERS if self._has(n))})")
        with self.lock, self.grid.reading():
            if layer == "rgb":
                image = cv2.cvtColor(self.grid.rgb[s, k], cv2.COLOR_RGB2BGR)
            elif layer == "depth":
                image = depth_colours(self.grid.depth[s, k])
            else:
                image = label_colours((self.grid.instance if layer == "instance" else self.grid.classes)[s, k])
        ok, data = cv2.imencode(".png", image)
        if not ok:
            raise RequestError(HTTPStatus.INTERNAL_SERVER_ERROR, f"{self.name}: state {s} view {k} did not encode")
        return data.tobytes()

    def occupancy_png(self) -> bytes:
        if self.grid.occupancy is None:
            raise RequestError(HTTPStatus.NOT_FOUND, f"{self.name}: the file has no occupancy map (map/occupancy)")
        return cv2.imencode(".png", self.grid.occupancy.raster)[1].tobytes()

    # -- paths -------------------------------------------------------------------------------
    def path(self, start: int, target: int) -> dict:
        """A shortest path from ``start`` to ``target`` over the move graph (breadth-first, in
        memory), every state's distance to ``target``, and the file's own shortest-path entry."""
        distance = distances_to(self.next_state, target)
        states, actions = [start], []
        if distance[start] > 0:
            while states[-1] != target:
                here = states[-1]
                action = next(a for a, t in enumerate(self.next_state[here].tolist())
                              if t >= 0 and distance[t] == distance[here] - 1)
                actions.append(action)
                states.append(int(self.next_state[here, action]))
        with self.lock, self.grid.reading():
            stored = int(self.grid.shortest_path[start, target])
        return {"start": start, "target": target, "distance": int(distance[start]), "file_distance": stored,
                "states": states if distance[start] >= 0 else [], "actions": [ACTION_NAMES[a] for a in actions],
                "distances": distance.tolist()}

    # -- the card and the checks -------------------------------------------------------------
    def card(self) -> dict:
        from gridnav.data.card import card_problems
        from gridnav.data.checksums import ATTR, datasets

        grid = self.grid
        with self.lock, grid.reading():
            recorded = [(d.name.lstrip("/"), ATTR in d.attrs) for d in datasets(grid._file)]

        return {"name": self.name, "source": str(grid.path), "card": grid.card.as_dict(),
                "card_problems": card_problems(grid._file.attrs), "provenance": _jsonable(grid.provenance),
                "schema_version": grid.schema_version, "created_with": grid.created_with,
                "checksums": {"recorded": sum(r for _, r in recorded), "datasets": len(recorded),
                              "missing": [name for name, r in recorded if not r]},
                "validation": self._validation}

    def validate(self) -> dict:
        """``gridnav validate``'s problems and the checksums' verification (every byte read);
        kept, since the file does not change while it is served."""
        if self._validation is None:
            from gridnav.data.checksums import verify
            from gridnav.data.validate import validate

            with self.lock:
                problems = validate(self.source)
                mismatched, unverified = verify(self.source) if not problems else ([], [])
            self._validation = {"valid": not problems and not mismatched, "problems": problems + mismatched,
                                "unverified": unverified}
        return self._validation

    def close(self):
        self.grid.close()


def distances_to(next_state: np.ndarray, target: int) -> np.ndarray:
    """(N,) int: the least number of actions from each state to ``target`` (-1 where it is
    unreachable), by breadth-first search backwards over the moves."""
    n = len(next_state)
    sources = [[] for _ in range(n)]
    for s, row in enumerate(next_state.tolist()):
        for t in row:
            if t >= 0:
                sources[t].append(s)
    distance = np.full(n, -1, np.int64)
    distance[target] = 0
    queue = deque([target])
    while queue:
        here = queue.popleft()
        for s in sources[here]:
            if distance[s] < 0:
                distance[s] = distance[here] + 1
                queue.append(s)
    return distance


def depth_colours(depth: np.ndarray) -> np.ndarray:
    """A depth view as a colour image: near bright, far dark, the invalid (0, NaN, inf) black."""
    d = np.asarray(depth, np.float64)
    ok = np.isfinite(d) & (d > 0)
    out = np.zeros(d.shape, np.uint8)
    if ok.any():
        lo, hi = np.percentile(d[ok], [1, 99])
        out[ok] = (255 * (1 - np.clip((d[ok] - lo) / max(hi - lo, 1e-6), 0, 1))).astype(np.uint8)
    image = cv2.applyColorMap(out, cv2.COLORMAP_VIRIDIS)
    image[~ok] = 0
    return image


def label_colours(labels: np.ndarray) -> np.ndarray:
    """A label map as colours: each id its own (a fixed hash), 0 (unlabelled) black."""
    ids = np.asarray(labels, np.uint32)
    mixed = (ids * np.uint32(2654435761)) >> np.uint32(8)
    image = np.stack([(mixed >> np.uint32(s)) & np.uint32(255) for s in (0, 8, 16)], axis=-1).astype(np.uint8)
    image |= 64
    image[ids == 0] = 0
    return image


def _jsonable(value):
    try:
        return json.loads(json.dumps(value, default=str))
    except (TypeError, ValueError):
        return str(value)


class Policy:
    """A trained run's policy over the served files (``--run``): per cell, its expected move
    toward a target; from a start, its greedy episode. Loaded once (needs torch)."""

    def __init__(self, run):
        from merlin.evaluate import load_run

        self.run = run
        self.loaded = load_run(run)
        self._envs = {}
        self.lock = threading.Lock()

    def moves(self, dataset: Dataset, target: int, start: int | None) -> dict:
        import torch

        from gridnav.env import GridNavEnv
        from merlin.models import images
        from merlin.plot_policy import _episode, cell_moves, resolve_target

        config, model, _ = self.loaded
        with self.lock:
            if dataset.index not in self._envs:
                self._envs[dataset.index] = GridNavEnv([dataset.source], image_size=config.image_size,
                                                       max_steps=config.max_steps, rewards=config.rewards(shaped=False))
            env = self._envs[dataset.index]
            _, env_index, _ = resolve_target(self.run, config, str(dataset.source), target)
            room = torch.tensor([env_index])
            grid = env.environments[0]
            with torch.no_grad():
                code = model.encode_target(images(grid.views[target, 0][None]))
            vectors = cell_moves(model, grid, code, room, "cpu", dataset.cell, dataset.rotation)
            path, reached = [], None
            if start is not None and start != target and grid.shortest_path[start, target] > 0:
                path, _, reached = _episode(env, model, code, room, "cpu", target, start, 0, True)
        step = float(dataset.grid.grid_step_m)
        return {"run": str(self.run), "env_index": env_index, "target": target,
                "arrows": [[*dataset.centre(c).tolist(), *(v * step).tolist()] for c, v in vectors],
                "episode": [int(s) for s in path], "reached": None if reached is None else bool(reached)}


class Viewer:
    """The served files and the request routing (:meth:`answer`), apart from any socket,
    so that the API can be called directly (the tests do)."""

    def __init__(self, sources, run=None):
        self.datasets = []
        try:
            for i, source in enumerate(sources):
                self.datasets.append(Dataset(i, source))
            self.policy = Policy(run) if run is not None else None
        except BaseException:
            self.close()
            raise

    def close(self):
        for dataset in self.datasets:
            dataset.close()

    def answer(self, target: str) -> tuple[int, str, bytes]:
        """(status, content type, body) of a GET of ``target`` (path and query)."""
        try:
            return self._route(target)
        except RequestError as error:
            return error.status, "application/json", _json({"error": str(error)})
        except GridnavError as error:  # a damaged chunk, a remote read that failed: said, not raised
            return HTTPStatus.INTERNAL_SERVER_ERROR, "application/json", _json({"error": one_line(error)})

    def _route(self, target: str):
        url = urllib.parse.urlsplit(target)
        path, query = url.path, urllib.parse.parse_qs(url.query)
        if path in PAGE:
            name, kind = PAGE[path]
            return HTTPStatus.OK, kind, resources.files("gridnav.view").joinpath("page", name).read_bytes()
        if path == "/api/files":
            return self._ok({"files": [d.facts() for d in self.datasets], "policy": self.policy is not None})
        match = re.fullmatch(r"/api/files/([^/]+)(/.*)", path)
        if not match:
            raise RequestError(HTTPStatus.NOT_FOUND, f"{path}: no such page or API call")
        dataset, rest = self._dataset(match.group(1)), match.group(2)
        if rest == "/map":
            return self._ok(dataset.map())
        if rest == "/occupancy.png":
            return HTTPStatus.OK, "image/png", dataset.occupancy_png()
        if rest == "/card":
            return self._ok(dataset.card())
        if rest == "/validate":
            return self._ok(dataset.validate())
        if rest == "/path":
            start, goal = (dataset.state_index(self._one(query, name)) for name in ("start", "target"))
            return self._ok(dataset.path(start, goal))
        if rest == "/policy":
            if self.policy is None:
                raise RequestError(HTTPStatus.NOT_FOUND, "no policy: start gridnav view with --run RUN")
            goal = dataset.state_index(self._one(query, "target"))
            start = dataset.state_index(self._one(query, "start")) if "start" in query else None
            return self._ok(self.policy.moves(dataset, goal, start))
        match = re.fullmatch(r"/states/([^/]+)(?:/views/([^/]+)\.png)?", rest)
        if match:
            s = dataset.state_index(match.group(1))
            if match.group(2) is None:
                return self._ok(dataset.state(s))
            layer = query.get("layer", ["rgb"])[0]
            return HTTPStatus.OK, "image/png", dataset.view_png(s, match.group(2), layer)
        raise RequestError(HTTPStatus.NOT_FOUND, f"{path}: no such API call")

    def _dataset(self, text: str) -> Dataset:
        if not re.fullmatch(r"\d+", text) or int(text) >= len(self.datasets):
            raise RequestError(HTTPStatus.NOT_FOUND, f"no file {text!r}; the files are 0..{len(self.datasets) - 1}")
        return self.datasets[int(text)]

    @staticmethod
    def _one(query: dict, name: str) -> str:
        values = query.get(name)
        if not values:
            raise RequestError(HTTPStatus.BAD_REQUEST, f"give ?{name}=STATE")
        return values[0]

    @staticmethod
    def _ok(payload) -> tuple[int, str, bytes]:
        return HTTPStatus.OK, "application/json", _json(payload)


def _json(payload) -> bytes:
    return json.dumps(payload, allow_nan=False, default=lambda v: None).encode()


class _Handler(BaseHTTPRequestHandler):
    protocol_version = "HTTP/1.1"

    def log_message(self, *args):  # quiet: the command prints what matters
        pass

    def do_GET(self):
        try:
            status, kind, body = self.server.viewer.answer(self.path)
        except Exception as error:  # a bug must not leave the page without an answer
            status, kind, body = (HTTPStatus.INTERNAL_SERVER_ERROR, "application/json",
                                  _json({"error": f"{type(error).__name__}: {one_line(error)[:300]}"}))
        self.send_response(status)
        self.send_header("Content-Type", kind)
        self.send_header("Content-Length", str(len(body)))
        self.send_header("Cache-Control", "no-store" if kind == "application/json" else "max-age=3600")
        self.end_headers()
        self.wfile.write(body)


@contextmanager
def running(viewer: Viewer, host: str = "127.0.0.1", port: int = 0):
    """Serve ``viewer`` from a background thread while the block runs; yields the base URL
    (the tests and ``tools/bench_view.py`` use it; the command serves in its own thread)."""
    server = make_server(viewer, host, port)
    threading.Thread(target=server.serve_forever, daemon=True).start()
    try:
        yield f"http://{host}:{server.server_address[1]}"
    finally:
        server.shutdown()
        server.server_close()


def make_server(viewer: Viewer, host: str = "127.0.0.1", port: int = 8765) -> ThreadingHTTPServer:
    """A server for ``viewer`` bound to ``host:port`` (port 0: any free one); call
    ``serve_forever``. A port in use is a GridnavError that says so."""
    try:
        server = ThreadingHTTPServer((host, port), _Handler)
    except OSError as error:
        raise GridnavError(f"cannot serve on {host}:{port}: {error.strerror or error}; "
                           f"pass another --port (0 picks a free one)") from None
    server.daemon_threads = True
    server.viewer = viewer
    return server
