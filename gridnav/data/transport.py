"""Grid files over HTTP(S): lazy reads with range requests.

h5py reads Python file objects, so :class:`HTTPFile` is all it takes to open a grid file on
a web server that answers HTTP range requests: HDF5 asks for the few blocks it needs (the
superblock, the object headers, the chunks read) and nothing else is transferred. Blocks are
kept in memory (``cache_bytes``, least recently used first out); consecutive missing blocks
are fetched in one request; the connection is kept open between requests. Standard library
only (``http.client``), so that every failure has its own message: a server that ignores
ranges, a missing file (404), a connection cut mid-read (retried once) and a file that changes
on the server between two reads (its ETag, Last-Modified or size differ) each raise a
:class:`RemoteError` naming the URL. :mod:`gridnav.data.cache` keeps verified whole copies;
:mod:`gridnav.data.remote` is the public module of both.
"""


import http.client
import io
import ssl
import urllib.parse
from collections import OrderedDict
from pathlib import Path

from gridnav.errors import GridnavError, one_line

#: Environment variable naming the cache folder of whole downloaded files.
TIMEOUT_S = 30.0
REDIRECTS = 5


class RemoteError(GridnavError):
    """A grid file over HTTP(S) could not be read; the message names the URL."""


def url_problem(url: str) -> str | None:
    """Why ``url`` is not an address gridnav can read from (a malformed host or port, another
    scheme), in a user's words; None when it is one."""
    try:
        target = urllib.parse.urlsplit(url)
        target.port  # noqa: B018 - parses the port, refusing one that is not a number in range
    except ValueError as error:
        return f"not a valid URL ({error}); write it as http://HOST[:PORT]/PATH"
    if target.scheme not in ("http", "https") or not target.hostname:
        return "not an http:// or https:// address with a host"
    return None


def is_url(source) -> bool:
    return isinstance(source, str) and source.lower().startswith(("http://", "https://"))


def source_name(source):
    """A URL as given (a string), a local path as a Path."""
    return source if is_url(source) else Path(source)


class HTTPFile(io.RawIOBase):
    """A read-only, seekable file object over an HTTP(S) URL, read with range requests.

    ``transferred`` counts the body bytes received and ``requests`` the requests made.
    """

    def __init__(self, url: str, *, block_size: int = 1 << 14, cache_bytes: int = 64 << 20,
                 timeout: float = TIMEOUT_S):
        super().__init__()
        self.url, self.block_size, self.timeout = url, int(block_size), timeout
        self._blocks: OrderedDict[int, bytes] = OrderedDict()
        self._max_blocks = max(4, cache_bytes // self.block_size)
        self._connection = None
        self._position = 0
        self.transferred = self.requests = 0
        self.size = None
        self.validator = None  # (ETag, Last-Modified) of the first response
        problem = url_problem(url)
        if problem:
            raise RemoteError(f"{url}: {problem}")
        self._target = urllib.parse.urlsplit(url)
        first = self._fetch(0, self.block_size - 1)
        self._store(0, first)

    # -- the HTTP side ---------------------------------------------------------------------
    def _connect(self):
        if self._connection is None:
            target = self._target
            if target.scheme == "https":
                self._connection = http.client.HTTPSConnection(target.netloc, timeout=self.timeout,
                                                               context=ssl.create_default_context())
            else:
                self._connection = http.client.HTTPConnection(target.netloc, timeout=self.timeout)
        return self._connection

    def _drop_connection(self):
        if self._connection is not None:
            self._connection.close()
            self._connection = None

    def _fetch(self, start: int, end: int) -> bytes:
        """Bytes ``start..end`` (inclusive, clipped to the file) in one range request, retried
        once on a new connection when the connection fails."""
        if self.size is not None:
            end = min(end, self.size - 1)
        try:
            return self._range(start, end)
        except (TimeoutError, http.client.HTTPException, OSError):
            self._drop_connection()  # once more, on a new connection
        try:
            return self._range(start, end)
        except (TimeoutError, http.client.HTTPException, OSError) as error:
            self._drop_connection()
            text = one_line(error) or type(error).__name__
            raise RemoteError(f"{self.url}: the connection failed while reading bytes {start}-{end} ({text}); "
                              f"check the server and try again") from None

    def _range(self, start: int, end: int) -> bytes:
        path = self._target.path or "/"
        if self._target.query:
            path += "?" + self._target.query
        for _ in range(REDIRECTS + 1):
            connection = self._connect()
            connection.request("GET", path, headers={"Range": f"bytes={start}-{end}", "Accept-Encoding": "identity",
                                                     "User-Agent": "gridnav"})
            response = connection.getresponse()
            self.requests += 1
            if response.status in (301, 302, 303, 307, 308) and response.getheader("Location"):
                response.read()
                location = urllib.parse.urljoin(self.url, response.getheader("Location"))
                self._drop_connection()
                self._target = urllib.parse.urlsplit(location)
                path = self._target.path + ("?" + self._target.query if self._target.query else "")
                continue
            break
        else:
            raise RemoteError(f"{self.url}: more than {REDIRECTS} redirects")
        body = response.read()
        self.transferred += len(body)
        if response.status == 404:
            raise RemoteError(f"{self.url}: HTTP 404 Not Found: there is no file at this address")
        if response.status == 200:
            raise RemoteError(f"{self.url}: the server ignores range requests (it sent the whole file, HTTP 200, "
                              f"to a request for bytes {start}-{end}), so the file cannot be read lazily; download "
                              f"it and open the local copy, or serve it from a server with range support")
        if response.status == 416:
            raise RemoteError(f"{self.url}: bytes {start}-{end} are beyond the end of the file on the server; it "
                              f"changed or is truncated: open it again")
        if response.status != 206:
            raise RemoteError(f"{self.url}: HTTP {response.status} {response.reason}")
        total = _content_range_total(response.getheader("Content-Range"), self.url)
        validator = (response.getheader("ETag"), response.getheader("Last-Modified"))
        if self.size is None:
            self.size, self.validator = total, validator
        elif total != self.size or _changed(self.validator, validator):
            raise RemoteError(f"{self.url}: the file changed on the server while it was being read (size "
                              f"{self.size} then {total}, ETag {self.validator[0]} then {validator[0]}); open it "
                              f"again")
        if len(body) != min(end, self.size - 1) - start + 1:
            raise ConnectionError(f"the response ended after {len(body)} of {end - start + 1} bytes")
        return body

    # -- the file side ---------------------------------------------------------------------
    def _store(self, first_block: int, data: bytes):
        for i in range(0, len(data), self.block_size):
            self._blocks[first_block + i // self.block_size] = data[i:i + self.block_size]
        while len(self._blocks) > self._max_blocks:
            self._blocks.popitem(last=False)

    def _block(self, index: int, last: int) -> bytes:
        if index in self._blocks:
            self._blocks.move_to_end(index)
            return self._blocks[index]
        run = index  # the missing blocks from here up to ``last``, in one request
        while run + 1 <= last and run + 1 not in self._blocks:
            run += 1
        data = self._fetch(index * self.block_size, (run + 1) * self.block_size - 1)
        self._store(index, data)
        return data[:self.block_size]

    def readinto(self, buffer) -> int:
        view = memoryview(buffer).cast("B")
        if self._position >= self.size or not len(view):
            return 0
        end = min(self._position + len(view), self.size)
        first, last = self._position // self.block_size, (end - 1) // self.block_size
        written = 0
        for index in range(first, last + 1):
            block = self._block(index, last)
            lo = self._position + written - index * self.block_size
            piece = block[lo:lo + (end - self._position - written)]
            view[written:written + len(piece)] = piece
            written += len(piece)
        self._position += written
        return written

    def readable(self) -> bool:
        return True

    def seekable(self) -> bool:
        return True

    def seek(self, offset: int, whence: int = io.SEEK_SET) -> int:
        base = {io.SEEK_SET: 0, io.SEEK_CUR: self._position, io.SEEK_END: self.size}[whence]
        self._position = max(0, base + offset)
        return self._position

    def tell(self) -> int:
        return self._position

    def close(self):
        self._drop_connection()
        super().close()


def _content_range_total(header, url) -> int:
    try:
        return int(header.rsplit("/", 1)[1])
    except (AttributeError, IndexError, ValueError):
        raise RemoteError(f"{url}: the server's answer to a range request has no usable Content-Range "
                          f"({header!r})") from None


def _changed(before, after) -> bool:
    """Whether two (ETag, Last-Modified) validators name different versions of a file."""
    return any(a is not None and b is not None and a != b for a, b in zip(before, after))


def open_hdf5(source, remote: list | None = None):
    """h5py.File of a local path or an http(s) URL, read-only. ``remote``, when given, gets the
    :class:`HTTPFile` appended (to close it, or to read its counters)."""
    import h5py

    if not is_url(source):
        return h5py.File(source, "r")
    handle = HTTPFile(source)
    try:
        f = h5py.File(handle, "r")
    except OSError as error:
        handle.close()
        raise RemoteError(f"{source}: not an HDF5 file ({one_line(error)[:120]}); is the address "
                          f"that of a gridnav grid file?") from None
    if remote is not None:
        remote.append(handle)
    return f
