"""The openpi-client websocket protocol on its own port: ``websockets``' Sans-I/O server protocol (the handshake,
framing, masking, size limit, answering pings and the close handshake are the library's) driven by a small asyncio
protocol, each frame answered by ``openpi_wire.OpenpiSession`` -- the same session the uvicorn routes ``/`` and
``/ws`` run, so the two ports answer alike.

    with OpenpiServer(host, "127.0.0.1", 8001, api_key=key) as ws:  # bound, serving from its own thread
        print(ws.url)                                                  # ws://127.0.0.1:8001

Why its own port: per frame, uvicorn + Starlette's ASGI websocket (message dicts, receive/send coroutines through
the ASGI queue) costs more than the bare openpi server's whole handling (``bench/inference.py``: the route's
overhead is 1.2-1.4x the bare server's with JPEG frames). Why not ``websockets.asyncio.serve``
(what openpi's ``WebsocketPolicyServer`` runs): a frame there wakes the handler's task through the message
assembler, and the reply goes out through an async send; here a frame of a quick policy (``PolicyHost.quick``,
a scripted expert or a cached chunk) is decoded, answered and written inside the read callback, with no task, no
future and no thread hop. A slower policy (a model) is called on a worker thread; the connection stops reading
until its answer is sent, so frames never queue up behind it. Reads go straight into one buffer per connection
(``BufferedProtocol``): no fresh bytes object per read of a large frame.

A handshake without the API key (when one is set) is refused with HTTP 403 and a body naming the header; a path
other than ``/`` or ``/ws`` with 404. As uvicorn's websocket does, a connection is pinged every 20 s and closed
(1011) when a ping goes unanswered until the next; one that sends no handshake within 10 s is closed.
"""

from __future__ import annotations

import asyncio
import logging
import struct
import threading
import time
from collections import deque
from typing import Any

from websockets.datastructures import MultipleValuesError
from websockets.exceptions import InvalidState
from websockets.frames import CloseCode, Opcode
from websockets.http11 import Request
from websockets.protocol import State
from websockets.server import ServerProtocol

from services.inference.host import PolicyHost
from services.inference.openpi_wire import OpenpiSession
from services.kit import bind_socket
from shared.kit import authorized
from shared.kit.auth import REFUSED as AUTH_REFUSED

log = logging.getLogger("ew2d.inference.ws")
PATHS = ("/", "/ws")
MAX_MESSAGE_BYTES = 64 << 20  # as uvicorn's ws_max_size on the HTTP port; a larger frame closes with 1009
READ_BUFFER_BYTES = 1 << 20
OPEN_TIMEOUT_S = 10.0  # a connection must complete its handshake within this
PING_INTERVAL_S = 20.0  # keepalive: a ping this often, the connection closed (1011) if the last one got no pong
REFUSED = AUTH_REFUSED + "\n"


class _Connection(asyncio.BufferedProtocol):
    """One client: bytes from the socket into the Sans-I/O protocol, its frames through the session, the replies
    and the protocol's own frames (pong, close) back to the socket."""

    def __init__(self, server: OpenpiServer):
        self.server = server
        self.ws = ServerProtocol(max_size=MAX_MESSAGE_BYTES, logger=log)  # no extensions: no compression
        self.session = OpenpiSession(server.host)
        self.buf = memoryview(bytearray(READ_BUFFER_BYTES))
        self.transport: asyncio.Transport | None = None
        self.frames: deque[tuple[float, bytes | str]] = deque()  # (arrival time, message) not answered yet
        self.parts: list[bytes] = []  # a fragmented message so far
        self.text = False  # the fragmented message is text
        self.busy = False  # a frame is on a worker thread
        self.write_paused = False
        self.reading = True
        self.ping: bytes | None = None  # the keepalive ping not answered yet
        self.timer: asyncio.TimerHandle | None = None

    # -------------------------------------------------------------------------------- asyncio callbacks
    def connection_made(self, transport: asyncio.Transport) -> None:
        self.transport = transport
        self.server.connections.add(self)
        self.timer = asyncio.get_running_loop().call_later(self.server.open_timeout_s, self._keepalive)

    def get_buffer(self, sizehint: int) -> memoryview:
        return self.buf

    def buffer_updated(self, nbytes: int) -> None:
        self.ws.receive_data(self.buf[:nbytes])  # copied into the protocol's reader
        self._events()

    def eof_received(self) -> None:
        self.ws.receive_eof()
        self._events()

    def connection_lost(self, exc: Exception | None) -> None:
        self.ws.receive_eof()  # idempotent: the protocol's state becomes CLOSED
        self.frames.clear()
        self.timer.cancel()
        self.server.connections.discard(self)

    def pause_writing(self) -> None:  # the client does not read its replies: stop reading its frames
        self.write_paused = True
        self._update_reading()

    def resume_writing(self) -> None:
        self.write_paused = False
        self._answer_queued()

    # -------------------------------------------------------------------------------- protocol
    def _events(self) -> None:
        for event in self.ws.events_received():
            if type(event) is Request:
                self._handshake(event)
                continue
            op = event.opcode
            if op is Opcode.BINARY or op is Opcode.TEXT:
                if event.fin:
                    self.frames.append((time.perf_counter(), event.data if op is Opcode.BINARY else ""))
                else:
                    self.parts, self.text = [event.data], op is Opcode.TEXT
            elif op is Opcode.CONT:
                self.parts.append(event.data)
                if event.fin:
                    self.frames.append((time.perf_counter(), "" if self.text else b"".join(self.parts)))
                    self.parts = []
            elif op is Opcode.PONG and event.data == self.ping:
                self.ping = None
            # PING, CLOSE: the protocol has queued its answer (pong, close reply); flushed below
        self._answer_queued()

    def _keepalive(self) -> None:
        """No handshake within the open timeout, or no pong to the last ping: close. Else ping again."""
        ws = self.ws
        if ws.state is not State.OPEN or self.ping is not None:
            if ws.state is State.OPEN:
                ws.fail(CloseCode.INTERNAL_ERROR, "keepalive ping timeout")
            self._flush()
            self.transport.close()
            return
        self.server.pings_sent += 1
        self.ping = struct.pack("!Q", self.server.pings_sent)
        ws.send_ping(self.ping)
        self._flush()
        self.timer = asyncio.get_running_loop().call_later(self.server.ping_interval_s, self._keepalive)

    def _handshake(self, request: Request) -> None:
        ws, path = self.ws, request.path.partition("?")[0]
        try:
            header = request.headers.get("Authorization")
        except MultipleValuesError:  # several Authorization headers: refused
            header = None
        if path not in PATHS:
            response = ws.reject(404, f"path: {path!r} is not served; use / or /ws\n")
        elif not authorized(header, self.server.api_key):
            response = ws.reject(403, REFUSED)
        else:
            response = ws.accept(request)  # 101, or 400/426 for a request that is no websocket handshake
        ws.send_response(response)  # the library logs it ("connection open", "HTTP response sent (403 ...)")
        if response.status_code == 101:
            ws.send_binary(self.session.hello())
            self.timer.cancel()
            self.timer = asyncio.get_running_loop().call_later(self.server.ping_interval_s, self._keepalive)

    def _answer_queued(self) -> None:
        """Answer the frames received so far, in order: a quick one here and now, a slow one on a worker thread
        (the rest wait for it). Then flush and pause reading while a frame is out or writes are paused."""
        session = self.session
        while self.frames and not self.busy and not self.write_paused and self.ws.state is State.OPEN:
            t0, frame = self.frames.popleft()
            if session.inline(len(frame)):
                reply, chunk, held = session.answer(frame)
                self._reply(reply, chunk, t0)
                del held, frame  # the frame's buffers are freed after the reply is written
            else:
                self.busy = True
                work = asyncio.get_running_loop().run_in_executor(None, session.answer, frame)
                work.add_done_callback(lambda f, t0=t0: self._answered(f, t0))
        self._flush()
        self._update_reading()

    def _answered(self, work: asyncio.Future, t0: float) -> None:
        self.busy = False
        try:
            reply, chunk, _ = work.result()
        except Exception:  # the session turns policy errors into text; anything else is a bug
            log.exception("openpi frame failed")
            self.ws.fail(CloseCode.INTERNAL_ERROR, "internal error")
        else:
            self._reply(reply, chunk, t0)
        self._answer_queued()

    def _reply(self, reply: bytes | str, chunk: Any, t0: float) -> None:
        try:
            if chunk is not None:
                self.ws.send_binary(reply)
            else:
                self.ws.send_text(reply.encode())
        except InvalidState:  # closing meanwhile: nobody to answer
            return
        self._flush()
        self.session.sent(chunk, t0)

    def _flush(self) -> None:
        transport = self.transport
        for data in self.ws.data_to_send():
            if data:
                transport.write(data)
            else:  # the protocol is done (close handshake, refused handshake): a server closes TCP first
                transport.close()

    def _update_reading(self) -> None:
        want = not self.busy and not self.write_paused
        if want != self.reading and not self.transport.is_closing():
            self.reading = want
            (self.transport.resume_reading if want else self.transport.pause_reading)()

    def going_away(self) -> None:
        if self.ws.state is State.OPEN:
            self.ws.send_close(CloseCode.GOING_AWAY, "server stopping")
        self._flush()
        self.transport.close()


class OpenpiServer:
    """The openpi protocol over ``host`` on (``bind``, ``port``; 0 = any free port), served from its own thread and
    event loop once entered; ``url`` says where. Leaving closes every connection (1001) and the socket."""

    def __init__(self, host: PolicyHost, bind: str = "127.0.0.1", port: int = 8001, *, api_key: str | None = None,
                 open_timeout_s: float = OPEN_TIMEOUT_S, ping_interval_s: float = PING_INTERVAL_S):
        self.host, self.api_key = host, api_key
        self.open_timeout_s, self.ping_interval_s = open_timeout_s, ping_interval_s
        self.pings_sent = 0
        self.sock = bind_socket(bind, port)  # before READY: a client that read it can connect at once
        self.url = f"ws://{bind}:{self.sock.getsockname()[1]}"
        self.connections: set[_Connection] = set()
        self._loop: asyncio.AbstractEventLoop | None = None
        self._thread = threading.Thread(target=self._run, name="openpi-ws", daemon=True)
        self._started = threading.Event()
        self._error: BaseException | None = None

    def __enter__(self) -> OpenpiServer:
        self._thread.start()
        self._started.wait()
        if self._error is not None:
            raise self._error
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()

    def _run(self) -> None:
        self._loop = loop = asyncio.new_event_loop()
        asyncio.set_event_loop(loop)
        try:
            server = loop.run_until_complete(loop.create_server(lambda: _Connection(self), sock=self.sock))
        except BaseException as e:  # noqa: BLE001 (handed to the thread that entered)
            self._error = e
            self._started.set()
            loop.close()
            return
        self._started.set()
        try:
            loop.run_forever()
        finally:
            for conn in list(self.connections):
                conn.going_away()
            server.close()
            loop.run_until_complete(asyncio.sleep(0))  # let the transports flush their close frames
            loop.run_until_complete(loop.shutdown_default_executor())
            loop.close()

    def close(self) -> None:
        if self._thread.is_alive() and self._loop is not None:
            self._loop.call_soon_threadsafe(self._loop.stop)
            self._thread.join(10)
        self.sock.close()
