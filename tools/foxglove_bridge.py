"""The WebSocket front door of a Foxglove server: clients of both subprotocol names connect.

The foxglove SDK's server speaks the Foxglove WebSocket protocol under the subprotocol name
``foxglove.sdk.v1`` and answers a client that offers only the older name ``foxglove.websocket.v1``
(Lichtblick before its December 2025 releases, older Foxglove Studio builds) with HTTP 400, although
the protocol is the same under both names.  :class:`SubprotocolBridge` listens where the user asked,
reads each client's opening handshake, offers the SDK server (on a private loopback port) the name it
knows, gives the client back the name it asked for, and from then on relays the bytes unchanged
(WebSocket frames do not depend on the subprotocol's name; the handshake's accept key depends only on
the client's key).
"""

from __future__ import annotations

import contextlib
import re
import socket
import threading

#: the subprotocol names of the one Foxglove WebSocket protocol: the SDK's, then the older one
SDK_NAME = "foxglove.sdk.v1"
OLD_NAME = "foxglove.websocket.v1"
_HEADER_END = b"\r\n\r\n"
_PROTOCOL = re.compile(rb"^(sec-websocket-protocol:[ \t]*)([^\r\n]*)", re.I | re.M)


def _read_head(sock: socket.socket, limit: int = 65536) -> tuple[bytes, bytes]:
    """(the HTTP head up to and including the blank line, bytes read past it); b"" heads at EOF."""
    buf = b""
    while _HEADER_END not in buf:
        chunk = sock.recv(4096)
        if not chunk or len(buf) > limit:
            return b"", b""
        buf += chunk
    k = buf.index(_HEADER_END) + len(_HEADER_END)
    return buf[:k], buf[k:]


def offer_for_server(head: bytes) -> tuple[bytes, str | None]:
    """The client's handshake as the SDK server must see it, and the name to give the client back
    (None: leave the answer as it is)."""
    m = _PROTOCOL.search(head)
    if m is None:
        return head, None
    offered = [p.strip().decode("latin-1") for p in m.group(2).split(b",")]
    if SDK_NAME in offered or OLD_NAME not in offered:
        return head, None
    return head[: m.start(2)] + SDK_NAME.encode() + head[m.end(2) :], OLD_NAME


def answer_for_client(head: bytes, name: str | None) -> bytes:
    """The server's handshake answer with the subprotocol named as the client asked."""
    if name is None:
        return head
    return _PROTOCOL.sub(lambda m: m.group(1) + name.encode(), head, count=1)


def _pump(src: socket.socket, dst: socket.socket) -> None:
    with contextlib.suppress(OSError):
        while data := src.recv(65536):
            dst.sendall(data)
    for s in (src, dst):
        with contextlib.suppress(OSError):
            s.shutdown(socket.SHUT_RDWR)


class SubprotocolBridge:
    """Listen on ``host:port`` (TCP) and relay each client to the server at ``127.0.0.1:inner_port``,
    renaming the subprotocol in the handshake; ``connected`` is set at the first client's handshake."""

    def __init__(self, host: str, port: int, inner_port: int):
        self.inner_port = inner_port
        self.sock = socket.create_server((host, port), reuse_port=False)
        self.port = self.sock.getsockname()[1]
        self.connected = threading.Event()
        self.clients = 0
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._accept, name="foxglove-bridge", daemon=True)
        self._thread.start()

    def _accept(self) -> None:
        self.sock.settimeout(0.2)
        while not self._stop.is_set():
            try:
                client, _ = self.sock.accept()
            except TimeoutError:
                continue
            except OSError:
                return
            threading.Thread(target=self._relay, args=(client,), daemon=True).start()

    def _relay(self, client: socket.socket) -> None:
        with contextlib.ExitStack() as stack:
            stack.callback(client.close)
            head, rest = _read_head(client)
            if not head:
                return
            head, name = offer_for_server(head)
            server = socket.create_connection(("127.0.0.1", self.inner_port), timeout=5.0)
            stack.callback(server.close)
            server.settimeout(None)
            server.sendall(head + rest)
            answer, more = _read_head(server)
            if not answer:
                return
            client.sendall(answer_for_client(answer, name) + more)
            if b" 101 " in answer.split(b"\r\n", 1)[0]:
                self.clients += 1
                self.connected.set()
            back = threading.Thread(target=_pump, args=(server, client), daemon=True)
            back.start()
            _pump(client, server)
            back.join()

    def stop(self) -> None:
        self._stop.set()
        with contextlib.suppress(OSError):
            self.sock.close()
        self._thread.join(timeout=2.0)
