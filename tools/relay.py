"""A TCP relay between zenoh clients and the router that degrades the link: delay, jitter, stalls, cut connections.

    python -m tools.relay --listen 127.0.0.1:7500 --target 127.0.0.1:7447 --delay-ms 10 --jitter-ms 10 \
        --stall-prob 0.02 --stall-ms 300 --cut-every-s 4 --seed 0

Services connect to the listen port (``EW2D_ZENOH_CONNECT=tcp/127.0.0.1:7500``) instead of the router's.

Why this model of loss: zenoh runs here over TCP, which never loses single bytes -- a lost segment shows up to the
application as a *stall*: the bytes behind it wait for the retransmission (>= 200 ms, Linux' minimum RTO), then
arrive in a burst. So each read chunk is delayed by ``delay + U(0, jitter)`` (never reordered: TCP delivers in
order), with probability ``stall_prob`` it (and everything behind it) is held ``stall_ms`` more, and every
``cut_every_s`` (and on SIGUSR1) all connections are aborted -- a link that goes away (cable, Wi-Fi, NAT timeout); zenoh then
reconnects by itself. Dropping datagrams on zenoh's UDP transport would model loss differently, but the services
run on TCP, and UDP loss inside zenoh is not what they would see.

Prints ``READY tcp/HOST:PORT`` once listening, ``CUT <n> connections=<m>`` at each cut and ``STATS {json}`` on
SIGTERM / SIGINT. Seeded: the same ``--seed`` gives the same delays and stalls for the same traffic.
"""

from __future__ import annotations

import argparse
import asyncio
import json
import random
import signal
from dataclasses import asdict, dataclass


@dataclass
class LinkModel:
    delay_ms: float = 0.0
    jitter_ms: float = 0.0
    stall_prob: float = 0.0
    stall_ms: float = 300.0
    cut_every_s: float = 0.0  # 0: never

    def __post_init__(self):
        for name in ("delay_ms", "jitter_ms", "stall_ms", "cut_every_s"):
            if getattr(self, name) < 0:
                raise ValueError(f"{name}: must be >= 0, got {getattr(self, name)}")
        if not 0.0 <= self.stall_prob <= 1.0:
            raise ValueError(f"stall_prob: must be in [0, 1], got {self.stall_prob}")


@dataclass
class RelayStats:
    connections: int = 0
    chunks: int = 0
    bytes: int = 0
    stalls: int = 0
    cuts: int = 0


def _endpoint(text: str, flag: str) -> tuple[str, int]:
    host, sep, port = text.rpartition(":")
    if not sep or not host or not port.isdigit() or not 0 <= int(port) <= 65535:
        raise argparse.ArgumentTypeError(f"{flag}: expected HOST:PORT, got {text!r}")
    return host, int(port)


class Relay:
    def __init__(self, target: tuple[str, int], model: LinkModel, seed: int = 0):
        self.target, self.model = target, model
        self.rng = random.Random(seed)
        self.stats = RelayStats()
        self._writers: set[asyncio.StreamWriter] = set()

    def _due(self, last_due: float, now: float) -> float:
        m = self.model
        due = now + (m.delay_ms + self.rng.uniform(0.0, m.jitter_ms)) / 1e3
        if m.stall_prob and self.rng.random() < m.stall_prob:
            self.stats.stalls += 1
            due += m.stall_ms / 1e3
        return max(due, last_due)  # in order, as TCP delivers

    async def _pump(self, reader: asyncio.StreamReader, writer: asyncio.StreamWriter) -> None:
        loop = asyncio.get_running_loop()
        queue: asyncio.Queue[tuple[float, bytes]] = asyncio.Queue()

        async def send() -> None:
            while True:
                due, data = await queue.get()
                if not data:
                    break
                await asyncio.sleep(max(0.0, due - loop.time()))
                writer.write(data)
                await writer.drain()

        sender = asyncio.create_task(send())
        last_due = 0.0
        try:
            while data := await reader.read(65536):
                last_due = self._due(last_due, loop.time())
                self.stats.chunks += 1
                self.stats.bytes += len(data)
                await queue.put((last_due, data))
            await queue.put((last_due, b""))
            await sender
        except (ConnectionError, OSError):
            pass
        finally:
            sender.cancel()
            writer.close()

    async def _serve(self, reader: asyncio.StreamReader, writer: asyncio.StreamWriter) -> None:
        try:
            up_reader, up_writer = await asyncio.open_connection(*self.target)
        except OSError:
            writer.close()  # no router: the client retries, as it would against the router itself
            return
        self.stats.connections += 1
        self._writers |= {writer, up_writer}
        try:
            await asyncio.gather(self._pump(reader, up_writer), self._pump(up_reader, writer))
        except asyncio.CancelledError:  # the relay is shutting down: the connection just ends
            pass
        finally:
            self._writers -= {writer, up_writer}

    def cut(self) -> int:
        """Abort every open connection (both sides); the number of client connections cut."""
        n = len(self._writers) // 2
        for w in list(self._writers):
            w.transport.abort()
        self._writers.clear()
        self.stats.cuts += 1
        return n

    def cut_and_report(self) -> None:
        n = self.cut()
        print(f"CUT {self.stats.cuts} connections={n}", flush=True)

    async def run(self, listen: tuple[str, int], stop: asyncio.Event) -> None:
        server = await asyncio.start_server(self._serve, *listen)
        host, port = server.sockets[0].getsockname()[:2]
        asyncio.get_running_loop().add_signal_handler(signal.SIGUSR1, self.cut_and_report)
        print(f"READY tcp/{host}:{port}", flush=True)
        async with server:
            every = self.model.cut_every_s
            while not stop.is_set():
                try:
                    await asyncio.wait_for(stop.wait(), timeout=every if every > 0 else None)
                except asyncio.TimeoutError:
                    self.cut_and_report()
        print("STATS " + json.dumps(asdict(self.stats)), flush=True)


def main(argv: list[str] | None = None) -> None:
    ap = argparse.ArgumentParser(prog="python -m tools.relay", description=__doc__.split("\n\n")[0])
    ap.add_argument("--listen", required=True, type=lambda t: _endpoint(t, "--listen"), help="HOST:PORT (0: any)")
    ap.add_argument("--target", required=True, type=lambda t: _endpoint(t, "--target"), help="router HOST:PORT")
    for f in LinkModel.__dataclass_fields__.values():
        ap.add_argument("--" + f.name.replace("_", "-"), type=float, default=f.default)
    ap.add_argument("--seed", type=int, default=0)
    a = ap.parse_args(argv)
    try:
        model = LinkModel(**{f: getattr(a, f) for f in LinkModel.__dataclass_fields__})
    except ValueError as e:
        ap.error("--" + str(e).replace("_", "-", 1))

    async def amain() -> None:
        stop = asyncio.Event()
        loop = asyncio.get_running_loop()
        for sig in (signal.SIGTERM, signal.SIGINT):
            loop.add_signal_handler(sig, stop.set)
        await Relay(a.target, model, a.seed).run(a.listen, stop)

    asyncio.run(amain())


if __name__ == "__main__":
    main()
