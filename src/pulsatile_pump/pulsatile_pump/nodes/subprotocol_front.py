"""A loopback front for foxglove-sdk's WebSocket server that also speaks `foxglove.websocket.v1`.

foxglove-sdk 0.30.3 accepts only the `foxglove.sdk.v1` subprotocol and answers
`400 Missing expected sec-websocket-protocol header` to a client that offers only
`foxglove.websocket.v1` (the official npm client @foxglove/ws-protocol 0.8.0, Lichtblick
before its subprotocol change), and it has no option to accept both. The messages are the
same on the wire (a client offering both gets sdk.v1 and works), so this front accepts the
connection, offers the SDK `foxglove.sdk.v1` in place of a lone `foxglove.websocket.v1`, and
names the client's own subprotocol in the answer. The WebSocket key and accept hash do not
depend on the subprotocol, so nothing else changes; after the handshake it copies bytes both
ways. A client that offers sdk.v1 goes through untouched.

    front = SubprotocolFront("127.0.0.1", 8765, backend_port=server.port)   # then front.close()
"""

from __future__ import annotations

import contextlib
import re
import socket
import threading

SDK_SUBPROTOCOL = "foxglove.sdk.v1"
LEGACY_SUBPROTOCOL = "foxglove.websocket.v1"
MAX_HEAD_BYTES = 16384
"""A WebSocket upgrade request is a few hundred bytes; a longer head is not one."""
_PROTOCOL_HEADER = re.compile(rb"^sec-websocket-protocol:[ \t]*(.*?)[ \t]*$", re.IGNORECASE | re.MULTILINE)


def _read_head(sock: socket.socket) -> tuple[bytes, bytes]:
    """(HTTP head up to and including the blank line, bytes already read past it)."""
    data = b""
    while b"\r\n\r\n" not in data:
        chunk = sock.recv(4096)
        if not chunk or len(data) > MAX_HEAD_BYTES:
            raise ConnectionError("no HTTP head")
        data += chunk
    end = data.index(b"\r\n\r\n") + 4
    return data[:end], data[end:]


def offered(head: bytes) -> list[str]:
    """The subprotocols a request offers (every Sec-WebSocket-Protocol header, comma separated)."""
    names: list[str] = []
    for match in _PROTOCOL_HEADER.finditer(head.replace(b"\r\n", b"\n")):
        names += [n.strip() for n in match.group(1).decode("latin-1").split(",") if n.strip()]
    return names


def _set_protocol(head: bytes, name: str) -> bytes:
    """The head with its Sec-WebSocket-Protocol header(s) replaced by one naming `name`."""
    lines = [line for line in head.split(b"\r\n") if not line.lower().startswith(b"sec-websocket-protocol:")]
    return b"\r\n".join([*lines[:1], b"Sec-WebSocket-Protocol: " + name.encode(), *lines[1:]])


class SubprotocolFront:
    """Listens on host:port and hands each connection to the SDK server on 127.0.0.1:backend_port."""

    def __init__(self, host: str, port: int, backend_port: int):
        self.backend = ("127.0.0.1", int(backend_port))
        self.listener = socket.create_server((host, int(port)))
        self.port = int(self.listener.getsockname()[1])
        self.connections = 0
        self.translated = 0
        """Connections that offered only foxglove.websocket.v1 (served through sdk.v1)."""
        self._closing = threading.Event()
        self._sockets: set[socket.socket] = set()
        self._lock = threading.Lock()
        threading.Thread(target=self._accept, name="foxglove_front", daemon=True).start()

    def _accept(self) -> None:
        while not self._closing.is_set():
            try:
                client, _ = self.listener.accept()
            except OSError:
                return  # closed
            threading.Thread(target=self._serve, args=(client,), daemon=True).start()

    def _track(self, sock: socket.socket) -> None:
        with self._lock:
            self._sockets.add(sock)

    def _serve(self, client: socket.socket) -> None:
        self._track(client)
        try:
            head, rest = _read_head(client)
            names = offered(head)
            translate = LEGACY_SUBPROTOCOL in names and SDK_SUBPROTOCOL not in names
            backend = socket.create_connection(self.backend)
            self._track(backend)
            backend.sendall((_set_protocol(head, SDK_SUBPROTOCOL) if translate else head) + rest)
            answer, early = _read_head(backend)
            if translate and b" 101 " in answer.split(b"\r\n", 1)[0]:
                answer = _set_protocol(answer, LEGACY_SUBPROTOCOL)
            client.sendall(answer + early)
            with self._lock:
                self.connections += 1
                self.translated += int(translate)
            pump = threading.Thread(target=self._copy, args=(backend, client), daemon=True)
            pump.start()
            self._copy(client, backend)
            pump.join()
        except OSError:
            pass
        finally:
            self._drop(client)

    def _copy(self, source: socket.socket, target: socket.socket) -> None:
        try:
            while chunk := source.recv(65536):
                target.sendall(chunk)
        except OSError:
            pass
        finally:  # one side ended: end the other, so both pumps stop
            self._drop(target)
            self._drop(source)

    def _drop(self, sock: socket.socket) -> None:
        with self._lock:
            self._sockets.discard(sock)
        with contextlib.suppress(OSError):
            sock.shutdown(socket.SHUT_RDWR)
        sock.close()

    def close(self) -> None:
        """Stop listening and end every connection."""
        self._closing.set()
        with contextlib.suppress(OSError):
            self.listener.shutdown(socket.SHUT_RDWR)
        self.listener.close()
        with self._lock:
            open_sockets = list(self._sockets)
        for sock in open_sockets:
            self._drop(sock)
