"""A TCP server that accepts connections and never says a word: a Dask scheduler that hangs, for the tests of
``--scheduler`` (a sweep must give up within its timeout, in one line)."""

from __future__ import annotations

import socket
import threading


def silent_server() -> tuple[socket.socket, int]:
    """The listening socket (close it to stop) and its port on 127.0.0.1; a daemon thread accepts and holds every
    connection without reading or writing."""
    server = socket.socket()
    server.bind(("127.0.0.1", 0))
    server.listen(8)
    held: list[socket.socket] = []

    def accept() -> None:
        while True:
            try:
                held.append(server.accept()[0])
            except OSError:
                return

    threading.Thread(target=accept, daemon=True).start()
    return server, server.getsockname()[1]
