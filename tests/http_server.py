"""A web server on the loopback interface for the HTTP reading tests: serves one folder with
range requests, or misbehaves as asked (no range support, a cut connection, a file that
changes between requests)."""

import os
import re
import socket
import sys
import threading
from contextlib import contextmanager
from http.server import BaseHTTPRequestHandler, ThreadingHTTPServer
from pathlib import Path


class Handler(BaseHTTPRequestHandler):
    protocol_version = "HTTP/1.1"  # keep-alive, as real servers

    def log_message(self, *args):
        pass

    def do_GET(self):
        server = self.server
        server.requests += 1
        path = server.root / self.path.lstrip("/").split("?")[0]
        if not path.is_file():
            self.send_response(404)
            self.send_header("Content-Length", "0")
            self.end_headers()
            return
        data = path.read_bytes()
        etag = f'"{os.stat(path).st_mtime_ns}-{len(data)}"'
        if server.mode == "changes" and server.requests > 1:
            etag = '"another-version"'
        match = re.fullmatch(r"bytes=(\d+)-(\d*)", self.headers.get("Range", ""))
        if match is None or server.mode == "no-ranges":
            self.send_response(200)
            self.send_header("Content-Length", str(len(data)))
            self.send_header("ETag", etag)
            self.end_headers()
            self.wfile.write(data)
            return
        start = int(match[1])
        end = min(int(match[2]) if match[2] else len(data) - 1, len(data) - 1)
        body = data[start:end + 1]
        self.send_response(206)
        self.send_header("Content-Range", f"bytes {start}-{end}/{len(data)}")
        self.send_header("Content-Length", str(len(body)))
        self.send_header("ETag", etag)
        self.end_headers()
        if server.mode == "cut" and server.requests > 1:
            self.wfile.write(body[:len(body) // 2])  # then the connection drops
            self.wfile.flush()
            self.close_connection = True
            self.connection.shutdown(socket.SHUT_RDWR)  # at once, whoever else holds the socket
            return
        self.wfile.write(body)
        server.sent += len(body)


class QuietServer(ThreadingHTTPServer):
    def handle_error(self, request, client_address):
        """A client that hung up mid-response (the tests' cut connections do) is not an error to
        print: its traceback would land in the output a test reads."""
        if not isinstance(sys.exc_info()[1], (BrokenPipeError, ConnectionResetError)):
            super().handle_error(request, client_address)


@contextmanager
def serving(root, mode: str = "ranges"):
    """A server for the files under ``root``; yields it (``.url`` its base address, ``.mode``
    changeable, ``.requests`` and ``.sent`` its counters)."""
    server = QuietServer(("127.0.0.1", 0), Handler)
    server.root, server.mode, server.requests, server.sent = Path(root), mode, 0, 0
    server.url = f"http://127.0.0.1:{server.server_address[1]}"
    # a short poll: shutdown() waits up to one interval (the default, 0.5 s, in every test's teardown)
    thread = threading.Thread(target=server.serve_forever, kwargs={"poll_interval": 0.02}, daemon=True)
    thread.start()
    try:
        yield server
    finally:
        server.shutdown()
        server.server_close()
