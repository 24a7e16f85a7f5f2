"""Grid files over HTTP(S), the public module: lazy reads with range requests
(:mod:`gridnav.data.transport`: :class:`HTTPFile`, :func:`open_hdf5`, :class:`RemoteError`, ...)
and a verified local cache of whole copies (:mod:`gridnav.data.cache`: :func:`fetch`,
:func:`local_copy`, ``GRIDNAV_CACHE``).
"""

from gridnav.data.cache import CACHE_ENV, cache_folder, fetch, local_copy
from gridnav.data.transport import (
    REDIRECTS,
    TIMEOUT_S,
    HTTPFile,
    RemoteError,
    is_url,
    open_hdf5,
    source_name,
    url_problem,
)

__all__ = ["CACHE_ENV", "REDIRECTS", "TIMEOUT_S", "HTTPFile", "RemoteError", "cache_folder", "fetch", "is_url",
           "local_copy", "open_hdf5", "source_name", "url_problem"]
