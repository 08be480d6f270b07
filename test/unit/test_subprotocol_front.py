"""nodes/subprotocol_front.py on real loopback sockets, against a stand-in for the SDK's handshake."""

from __future__ import annotations

import socket
import threading

import pytest
from pulsatile_pump.nodes.subprotocol_front import SubprotocolFront, offered

REQUEST = (
    "GET / HTTP/1.1\r\nHost: 127.0.0.1\r\nUpgrade: websocket\r\nConnection: Upgrade\r\n"
    "Sec-WebSocket-Key: dGhlIHNhbXBsZSBub25jZQ==\r\nSec-WebSocket-Version: 13\r\n{protocols}\r\n"
)


class SdkStandIn:
    """Answers like foxglove-sdk 0.30.3: 101 with sdk.v1 when offered, else 400; then echoes."""

    def __init__(self):
        self.server = socket.create_server(("127.0.0.1", 0))
        self.port = self.server.getsockname()[1]
        self.heads: list[bytes] = []
        threading.Thread(target=self._serve, daemon=True).start()

    def _serve(self) -> None:
        conn, _ = self.server.accept()
        with conn:
            head = b""
            while b"\r\n\r\n" not in head:
                head += conn.recv(4096)
            self.heads.append(head)
            if "foxglove.sdk.v1" in offered(head):
                conn.sendall(b"HTTP/1.1 101 Switching Protocols\r\n"
                             b"Sec-WebSocket-Protocol: foxglove.sdk.v1\r\n\r\n")
                while data := conn.recv(4096):
                    conn.sendall(data)
            else:
                conn.sendall(b"HTTP/1.1 400 Bad Request\r\n\r\nMissing expected sec-websocket-protocol")


def _handshake(port: int, protocols: str) -> tuple[bytes, socket.socket]:
    client = socket.create_connection(("127.0.0.1", port), timeout=10)
    client.sendall(REQUEST.format(protocols=protocols).encode())
    answer = b""
    while b"\r\n\r\n" not in answer:
        answer += client.recv(4096)
    return answer, client


@pytest.mark.parametrize(
    ("protocols", "answered", "sent_on"),
    [
        ("Sec-WebSocket-Protocol: foxglove.websocket.v1\r\n", "foxglove.websocket.v1", ["foxglove.sdk.v1"]),
        ("sec-websocket-protocol: foxglove.sdk.v1, foxglove.websocket.v1\r\n", "foxglove.sdk.v1",
         ["foxglove.sdk.v1", "foxglove.websocket.v1"]),
    ],
    ids=["websocket.v1 alone: translated", "sdk.v1 offered: untouched"],
)
def test_front_serves_either_subprotocol_and_then_copies_bytes(protocols, answered, sent_on):
    sdk = SdkStandIn()
    front = SubprotocolFront("127.0.0.1", 0, sdk.port)
    try:
        answer, client = _handshake(front.port, protocols)
        with client:
            assert answer.startswith(b"HTTP/1.1 101") and offered(answer) == [answered]
            assert offered(sdk.heads[0]) == sent_on
            client.sendall(b"\x81\x05hello")  # after the handshake: bytes both ways, unchanged
            assert client.recv(100) == b"\x81\x05hello"
    finally:
        front.close()


def test_front_passes_a_refusal_through():
    sdk = SdkStandIn()
    front = SubprotocolFront("127.0.0.1", 0, sdk.port)
    try:
        answer, client = _handshake(front.port, "Sec-WebSocket-Protocol: some.other.v1\r\n")
        client.close()
        assert answer.startswith(b"HTTP/1.1 400")
    finally:
        front.close()
