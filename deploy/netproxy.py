"""A small userspace UDP proxy that shapes a link: delay, jitter and loss per datagram.

    python -m deploy.netproxy --listen 10.231.0.1:7448 --upstream 127.0.0.1:7447 \\
        --delay-ms 20 --jitter-ms 5 --loss 0.01 --stats stats.json

Put it on the path of zenoh's QUIC link between two routers (QUIC is UDP, so dropping a
datagram is real packet loss, which QUIC detects and retransmits, just as on a lossy
radio link; a TCP stream cannot lose bytes in the middle, which is why the proxy works
on datagrams). Each datagram, in either direction, is dropped with probability
``loss``, otherwise delivered ``delay +- jitter`` (uniform) after it arrived, in arrival
order per direction (no reordering, as on one physical link). Bandwidth is not its job:
shape it with ``tc ... tbf`` on the interface. Every client address gets its own
upstream socket, so the server sees one stable peer per client.

``--stats FILE`` gets, every second and at exit, per direction: datagrams and bytes
received, dropped by the loss draw, dropped because the send failed (the link is down),
and delivered. Runs until SIGTERM/SIGINT. The kernel here has no netem; this replaces it.
"""

from __future__ import annotations

import argparse
import heapq
import json
import os
import random
import selectors
import signal
import socket
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

MAX_DATAGRAM = 65535


def _addr(text: str) -> tuple[str, int]:
    host, _, port = text.rpartition(":")
    if not host or not port.isdigit():
        raise argparse.ArgumentTypeError(f"{text!r} is not HOST:PORT")
    return host.strip("[]"), int(port)


@dataclass
class Direction:
    received: int = 0
    received_bytes: int = 0
    dropped: int = 0
    send_errors: int = 0
    delivered: int = 0
    delivered_bytes: int = 0
    last_due: float = 0.0

    def as_dict(self) -> dict[str, int]:
        return {"received": self.received, "received_bytes": self.received_bytes,
                "dropped": self.dropped, "send_errors": self.send_errors,
                "delivered": self.delivered, "delivered_bytes": self.delivered_bytes}


@dataclass
class Shape:
    delay_s: float = 0.0
    jitter_s: float = 0.0
    loss: float = 0.0

    def as_dict(self) -> dict[str, float]:
        return {"delay_ms": self.delay_s * 1e3, "jitter_ms": self.jitter_s * 1e3,
                "loss": self.loss}


@dataclass(order=True)
class _Pending:
    due: float
    order: int
    data: bytes = field(compare=False)
    sock: socket.socket = field(compare=False)
    dest: tuple[str, int] | None = field(compare=False)
    direction: Direction = field(compare=False)


class UdpProxy:
    def __init__(self, listen: tuple[str, int], upstream: tuple[str, int], shape: Shape,
                 seed: int | None = None, idle_s: float = 120.0) -> None:
        self.shape = shape
        self.upstream = upstream
        self.rng = random.Random(seed)
        self.idle_s = idle_s
        self.front = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self.front.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)
        self.front.bind(listen)
        self.front.setblocking(False)
        self.sel = selectors.DefaultSelector()
        self.sel.register(self.front, selectors.EVENT_READ, None)
        self.clients: dict[tuple[str, int], socket.socket] = {}
        self.last_seen: dict[tuple[str, int], float] = {}
        self.out = Direction()   # client -> upstream
        self.back = Direction()  # upstream -> client
        self.queue: list[_Pending] = []
        self._order = 0
        self.running = True

    # -- shaping ------------------------------------------------------------------------

    def _schedule(self, data: bytes, sock: socket.socket, dest: tuple[str, int] | None,
                  direction: Direction, now: float) -> None:
        direction.received += 1
        direction.received_bytes += len(data)
        if self.shape.loss > 0 and self.rng.random() < self.shape.loss:
            direction.dropped += 1
            return
        jitter = self.rng.uniform(-self.shape.jitter_s, self.shape.jitter_s)
        due = max(now + max(0.0, self.shape.delay_s + jitter), direction.last_due)
        direction.last_due = due
        self._order += 1
        heapq.heappush(self.queue, _Pending(due, self._order, data, sock, dest, direction))

    def _flush(self, now: float) -> None:
        while self.queue and self.queue[0].due <= now:
            item = heapq.heappop(self.queue)
            try:
                if item.dest is None:
                    item.sock.send(item.data)
                else:
                    item.sock.sendto(item.data, item.dest)
                item.direction.delivered += 1
                item.direction.delivered_bytes += len(item.data)
            except OSError:
                item.direction.send_errors += 1  # the link is down: the datagram is lost

    # -- sockets ------------------------------------------------------------------------

    def _client_socket(self, addr: tuple[str, int]) -> socket.socket:
        sock = self.clients.get(addr)
        if sock is None:
            sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
            sock.connect(self.upstream)
            sock.setblocking(False)
            self.sel.register(sock, selectors.EVENT_READ, addr)
            self.clients[addr] = sock
        return sock

    def _read(self, sock: socket.socket, client: tuple[str, int] | None, now: float) -> None:
        for _ in range(64):
            try:
                if client is None:
                    data, addr = sock.recvfrom(MAX_DATAGRAM)
                else:
                    data, addr = sock.recv(MAX_DATAGRAM), client
            except (BlockingIOError, InterruptedError):
                return
            except OSError:
                return  # e.g. ECONNREFUSED from an ICMP error: nothing to read
            self.last_seen[addr] = now
            if client is None:
                self._schedule(data, self._client_socket(addr), None, self.out, now)
            else:
                self._schedule(data, self.front, client, self.back, now)

    def _expire(self, now: float) -> None:
        for addr, seen in list(self.last_seen.items()):
            if now - seen > self.idle_s and addr in self.clients:
                sock = self.clients.pop(addr)
                self.sel.unregister(sock)
                sock.close()
                del self.last_seen[addr]

    def stats(self) -> dict[str, Any]:
        return {"shape": self.shape.as_dict(), "client_to_upstream": self.out.as_dict(),
                "upstream_to_client": self.back.as_dict(), "clients": len(self.clients),
                "t": time.time()}

    def run(self, stats_path: Path | None = None) -> None:
        last_stats = 0.0
        while self.running:
            now = time.monotonic()
            timeout = 0.2
            if self.queue:
                timeout = max(0.0, min(timeout, self.queue[0].due - now))
            for key, _ in self.sel.select(timeout):
                self._read(key.fileobj, key.data, time.monotonic())  # type: ignore[arg-type]
            now = time.monotonic()
            self._flush(now)
            if now - last_stats >= 1.0:
                last_stats = now
                self._expire(now)
                if stats_path is not None:
                    write_stats(stats_path, self.stats())
        if stats_path is not None:
            write_stats(stats_path, self.stats())


def write_stats(path: Path, stats: dict[str, Any]) -> None:
    tmp = path.with_suffix(path.suffix + ".tmp")
    tmp.write_text(json.dumps(stats, indent=1))
    os.replace(tmp, path)


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--listen", type=_addr, required=True, metavar="HOST:PORT")
    parser.add_argument("--upstream", type=_addr, required=True, metavar="HOST:PORT")
    parser.add_argument("--delay-ms", type=float, default=0.0, help="one-way delay")
    parser.add_argument("--jitter-ms", type=float, default=0.0, help="uniform +- around it")
    parser.add_argument("--loss", type=float, default=0.0, help="drop probability, 0..1")
    parser.add_argument("--seed", type=int, default=None)
    parser.add_argument("--stats", type=Path, default=None, metavar="FILE")
    args = parser.parse_args(argv)
    if not 0.0 <= args.loss < 1.0 or args.delay_ms < 0 or args.jitter_ms < 0:
        parser.error("need 0 <= loss < 1, delay >= 0, jitter >= 0")
    shape = Shape(args.delay_ms / 1e3, args.jitter_ms / 1e3, args.loss)
    proxy = UdpProxy(args.listen, args.upstream, shape, seed=args.seed)

    def stop(*_: Any) -> None:
        proxy.running = False

    signal.signal(signal.SIGTERM, stop)
    signal.signal(signal.SIGINT, stop)
    print(f"netproxy: udp {args.listen[0]}:{args.listen[1]} -> {args.upstream[0]}:"
          f"{args.upstream[1]}, delay {args.delay_ms:g} ms +- {args.jitter_ms:g} ms, "
          f"loss {args.loss:g}", flush=True)
    proxy.run(args.stats)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
