"""``gridnav view``: look at grid files in the browser (see :mod:`gridnav.view.server`)."""

from gridnav.view.server import Dataset, RequestError, Viewer, distances_to, make_server, running

__all__ = ["Dataset", "RequestError", "Viewer", "distances_to", "make_server", "running"]
