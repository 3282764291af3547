"""Reaching a running Dask scheduler within a bounded time: :func:`probe_scheduler`, :func:`connect_client`.

``distributed.Client(address, timeout=...)`` bounds the TCP connect, but not the handshake read
that follows it: a server that accepts the connection and never answers (a firewall that
swallows the traffic, a TLS port waiting for its ClientHello) keeps the client waiting for
minutes, and a server of another protocol (the dashboard's HTTP port, 8787) answers bytes that
Dask reads as a frame length of several EiB (a ``MemoryError``). So before any client is made,
:func:`probe_scheduler` opens a plain socket and reads the handshake a Dask server sends first
on every connection (an 8-byte length, then the packed frames), with one deadline for the
connect and the read; only an answer of that form is a scheduler. :func:`connect_client` then
makes the client with what is left of the deadline, in a helper thread it stops waiting for at
the deadline, and waits as long for at least one worker (a scheduler without workers would hold
the tasks for ever). Every failure is a ``ValueError`` that names the address and how to start a
scheduler.
"""
from __future__ import annotations

import socket
import struct
import threading
import time
from typing import Any

__all__ = ["HOW_TO_START", "probe_scheduler", "connect_client"]

#: How to start what the runner needs, appended to every connection error.
HOW_TO_START = ("start a scheduler with `dask-scheduler` (it listens on port 8786) and workers with "
                "`dask-worker tcp://HOST:8786`, then pass --scheduler dask://HOST:8786 "
                "(scheduler='dask://HOST:8786'), or use 'local:K' for K workers on this machine")

#: A Dask handshake is a few hundred bytes; a first frame length above this is another protocol.
_MAX_HANDSHAKE = 1 << 20
_Q = struct.Struct("Q")  # distributed.comm.tcp's frame-length format (native byte order)


def _fail(scheduler: str, address: str, what: str) -> ValueError:
    return ValueError(f"cannot reach the Dask scheduler at {scheduler} ({address}): {what}; {HOW_TO_START}")


def _read_exactly(sock: socket.socket, n: int, deadline: float) -> bytes:
    """``n`` bytes from ``sock`` before ``deadline`` (``time.monotonic``); fewer if the peer closes."""
    buf = bytearray()
    while len(buf) < n:
        left = deadline - time.monotonic()
        if left <= 0:
            raise TimeoutError
        sock.settimeout(left)
        chunk = sock.recv(min(n - len(buf), 65536))
        if not chunk:
            break
        buf += chunk
    return bytes(buf)


def probe_scheduler(address: str, timeout: float, scheduler: str | None = None) -> None:
    """Check that a Dask scheduler answers at ``address`` (``"tcp://HOST:PORT"``) within ``timeout`` seconds.

    Connects a plain TCP socket and reads the handshake a Dask server sends on every new connection
    (its 8-byte length, at most 1 MiB, then the packed frames); the connect and the read share one
    deadline, so a server that accepts and stays silent fails after ``timeout`` seconds, and one that
    answers another protocol fails at once. Nothing is sent; the socket is closed afterwards.

    Args:
        address: ``"tcp://HOST:PORT"``. timeout: seconds for the connect and the handshake together.
        scheduler: the address as the user wrote it (for the message; default ``address``).
    Raises:
        ValueError: nothing listens, no answer within ``timeout``, the connection closed, or an answer
            that is not Dask's handshake; the message names the address and how to start a scheduler.
    """
    shown = address if scheduler is None else scheduler
    host, _, port = address.removeprefix("tcp://").rpartition(":")
    host = host.strip("[]")
    if not address.startswith("tcp://") or not host or not port.isdigit():
        raise ValueError(f"a Dask scheduler's address must be 'tcp://HOST:PORT', got {address!r}")
    deadline = time.monotonic() + timeout
    try:
        sock = socket.create_connection((host, int(port)), timeout=timeout)
    except TimeoutError:
        raise _fail(shown, address, f"the TCP connection was not accepted within {timeout:g} s") from None
    except OSError as err:
        raise _fail(shown, address, f"cannot connect ({err.strerror or err})") from None
    with sock:
        try:
            head = _read_exactly(sock, _Q.size, deadline)
            if len(head) == _Q.size:
                (size,) = _Q.unpack(head)
                if not _Q.size <= size <= _MAX_HANDSHAKE:
                    raise _fail(shown, address, f"the server there answered {head!r}, which is not Dask's protocol "
                                                "(is it another service, e.g. the Dask dashboard's HTTP port 8787?)")
                body = _read_exactly(sock, size, deadline)
                n_frames = _Q.unpack_from(body)[0] if len(body) >= _Q.size else 0
                if len(body) == size and 1 <= n_frames <= 64 and _Q.size * (1 + n_frames) <= size:
                    return
                if len(body) == size:
                    raise _fail(shown, address, "the server there answered, but not with Dask's handshake "
                                                "(is it another service?)")
        except TimeoutError:
            raise _fail(shown, address, f"the server accepted the TCP connection but sent no Dask handshake within "
                                        f"{timeout:g} s (a firewall, a TLS port or another service?)") from None
        except OSError as err:
            raise _fail(shown, address, f"the connection failed during the handshake ({err.strerror or err})") from None
    raise _fail(shown, address, "the server closed the connection before a complete Dask handshake")


def connect_client(address: str, timeout: float, scheduler: str | None = None) -> Any:
    """A ``distributed.Client`` of the scheduler at ``address`` with at least one worker, within about ``timeout`` s.

    :func:`probe_scheduler` first; then the client is made with the time left, in a helper thread
    that is abandoned at the deadline (its connection attempt ends with its own timeout), and it
    waits for a first worker as long again.

    Raises:
        ValueError: no scheduler answers (see :func:`probe_scheduler`), the client does not connect in
            time, or the scheduler has no worker within ``timeout`` seconds; each naming the address.
    """
    from distributed import Client

    shown = address if scheduler is None else scheduler
    deadline = time.monotonic() + timeout
    probe_scheduler(address, timeout, shown)
    left = max(deadline - time.monotonic(), 1.0)
    box: dict[str, Any] = {}

    def make() -> None:
        try:
            box["client"] = Client(address, timeout=f"{left}s")
        except BaseException as err:  # noqa: BLE001 - handed to the caller below
            box["error"] = err

    thread = threading.Thread(target=make, name="i2f-dask-connect", daemon=True)
    thread.start()
    thread.join(left + 1.0)
    if thread.is_alive():
        raise _fail(shown, address, f"the scheduler answered but the client did not connect within {timeout:g} s")
    if "error" in box:
        err = box["error"]
        raise _fail(shown, address, f"{type(err).__name__}: {' '.join(str(err).split())}") from None
    client = box["client"]
    try:
        client.wait_for_workers(1, timeout=timeout)
    except BaseException as err:  # TimeoutError (distributed's WorkerStartTimeoutError), or an interrupt
        client.close()
        if not isinstance(err, Exception):
            raise
        raise ValueError(f"the Dask scheduler at {shown} ({address}) has no worker (none joined within {timeout:g} s): "
                         f"start workers with `dask-worker {address}` on machines that share the cache folder") from None
    return client
