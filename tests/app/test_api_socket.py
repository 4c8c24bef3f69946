"""The REST API's listening socket: connections accepted on it have Nagle's algorithm off (asyncio turns
it off only on sockets whose protocol is TCP; without it every answer on a kept-alive connection
waited for the client's delayed ACK)."""

from __future__ import annotations

import asyncio
import socket

from app.serve import free_port, listening_socket


def test_connections_accepted_on_the_api_socket_have_nagle_off():
    sock = listening_socket("127.0.0.1", free_port(), "REST API")
    assert sock.proto == socket.IPPROTO_TCP

    async def accepted_nodelay() -> int:
        loop = asyncio.get_running_loop()
        seen: asyncio.Future[int] = loop.create_future()

        class Probe(asyncio.Protocol):
            def connection_made(self, transport: asyncio.BaseTransport) -> None:
                conn = transport.get_extra_info("socket")
                seen.set_result(conn.getsockopt(socket.IPPROTO_TCP, socket.TCP_NODELAY))
                transport.close()

        server = await loop.create_server(Probe, sock=sock)
        _, writer = await asyncio.open_connection(*sock.getsockname()[:2])
        try:
            return await asyncio.wait_for(seen, 30)
        finally:
            writer.close()
            server.close()

    assert asyncio.run(accepted_nodelay()) == 1
