"""Reading every datagram a non-blocking UDP socket holds now (the links' and fakes' receive
loops; the socket is non-blocking, and ``select`` said it is readable or the caller polls)."""

from __future__ import annotations

import socket
from collections.abc import Iterator


def drain_datagrams(sock: socket.socket, max_bytes: int = 65536) -> Iterator[tuple[bytes, tuple]]:
    """Yield ``(data, address)`` for each datagram waiting on ``sock``, until none is left.

    Stops at the first ``OSError`` as well: an ICMP error reported on a later read (e.g.
    ``ECONNREFUSED`` after sending to a closed port) or a socket closed under the caller. A
    receive loop checks its own stop flag, or ``select`` fails on a closed socket, next.
    """
    while True:
        try:
            yield sock.recvfrom(max_bytes)
        except OSError:  # BlockingIOError (nothing left), InterruptedError, ICMP errors, closed
            return
