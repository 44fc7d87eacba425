"""The host's end of the PC link: a TCP endpoint for the firmware's link,
and the replay of a recorded run (``docs/pc_link.md``).

``omnisopc run SCENARIO --listen HOST:PORT`` serves the link core's frame
stream as a TCP endpoint: the bytes a client sends are cut into protocol
frames (:func:`firmware.link.protocol.split`) and pushed into the link
core's RX stream; the frames the firmware sends are written back to the
client. The simulation polls the (non-blocking) sockets at control-period
boundaries only, and pushes at most one frame per boundary, when the link
core's RX buffer is free (the MAC's one buffer: TCP would hold the next
segment until then), so the cycle a frame is delivered at is a boundary
cycle. Every delivered frame is recorded with that cycle (``link.jsonl`` in
the run folder, with the frames the firmware sent), and ``omnisopc run
--replay RUN_DIR`` pushes the same frames at the same cycles with no client:
the run is reproduced bit for bit.

Simulated time runs as fast as it can, or with ``realtime`` no faster than
the wall clock (the loop sleeps at a boundary that is ahead of it).

Only a loopback address may be bound without a token; any other needs one,
and the firmware checks it at ``hello`` (``AppConfig.link_token``).
"""

from __future__ import annotations

import ipaddress
import json
import os
import socket
import time
import weakref
from pathlib import Path

from firmware.link import protocol as P
from hdl.spec.soc import SoPCConfig, memory_map

from .args import UserError
from .backend import LINK_KIND
from .engine import LinkPort

__all__ = ["LinkIO", "TcpBridge", "Replay", "parse_bind", "parse_listen", "read_record",
           "RECORD_NAME", "LISTENING"]

#: the record of a link run, in its run folder
RECORD_NAME = "link.jsonl"
#: what ``omnisopc run --listen`` prints (stderr) before the address it listens on
LISTENING = "omnisopc run: listening on "


def parse_bind(text: str, option: str, example: str) -> tuple[str, int, bool]:
    """``HOST:PORT`` to bind a server to (``option``'s value, e.g. ``--listen``):
    ``(host, port, loopback)``, the host an IP address (``localhost`` is
    127.0.0.1), port 0 any free one; UserError naming the value otherwise."""
    if not isinstance(text, str) or ":" not in text:
        raise UserError(f"{option} {text!r}: expected HOST:PORT, e.g. {example}")
    host, _, port = text.rpartition(":")
    host = host.strip("[]")
    if host == "localhost":
        host = "127.0.0.1"
    try:
        addr = ipaddress.ip_address(host)
    except ValueError:
        raise UserError(f"{option} {text!r}: host {host!r} is not an IP address "
                        "(e.g. 127.0.0.1)") from None
    if not port.isdigit() or not 0 <= int(port) <= 65535:
        raise UserError(f"{option} {text!r}: port {port!r}, expected an integer in 0..65535 "
                        "(0: any free port)")
    return host, int(port), addr.is_loopback


def parse_listen(text: str, token: str | None) -> tuple[str, int]:
    """``HOST:PORT`` of ``--listen`` as ``(host, port)``; a non-loopback host
    needs ``token`` (UserError naming the value otherwise)."""
    host, port, loopback = parse_bind(text, "--listen", "127.0.0.1:5555")
    if not loopback and not token:
        raise UserError(f"--listen {text!r}: {host} is not a loopback address; binding it "
                        "needs --token (the client's hello must carry it)")
    return host, port


class LinkIO:
    """What the co-simulation loop calls with the link: :meth:`attach` once
    the engine exists, :meth:`period` at every control-period boundary,
    :meth:`close` at the end. Records every frame delivered (``rx``) and
    sent by the firmware (``tx``) with its cycle."""

    def __init__(self):
        self.port = None
        self.rx, self.tx = [], []           # (cycle, bytes)

    def attach(self, side, config: SoPCConfig) -> None:
        self.side = side
        self.port = LinkPort(side, config)
        link = next(p for p in memory_map(config).peripherals if p.kind == LINK_KIND)
        st = next(r for r in link.registers if r.name == "status")
        self._status = link.base + st.offset
        self._busy = 0
        for f in st.fields:
            if f.name in ("rx_full", "rx_busy"):
                self._busy |= 1 << f.shift
        self.clock_hz = config.clock_hz

    def rx_free(self) -> bool:
        """The link core's RX buffer is free and no frame is arriving."""
        return not self.side.peek(self._status) & self._busy

    def deliver(self, frame: bytes) -> int:
        c = self.port.push_rx_frame(frame)
        self.rx.append((c, bytes(frame)))
        return c

    def collect(self) -> list:
        """The frames the firmware sent since the last call."""
        out = []
        while True:
            f = self.port.pop_tx_frame()
            if f is None:
                return out
            self.tx.append((self.side.now(), f))
            out.append(f)

    def period(self, now: int) -> None:
        self.collect()

    def close(self) -> None:
        pass

    def report(self) -> dict:
        return {"frames_in": len(self.rx), "frames_out": len(self.tx),
                "bytes_in": sum(len(f) for _, f in self.rx),
                "bytes_out": sum(len(f) for _, f in self.tx)}

    def write_record(self, path: Path) -> None:
        """``link.jsonl``: one line per frame, ``{"dir", "cycle", "frame"}`` (hex)."""
        rows = [("rx", c, f) for c, f in self.rx] + [("tx", c, f) for c, f in self.tx]
        rows.sort(key=lambda r: (r[1], r[0] == "tx"))
        with open(path, "w", encoding="utf-8") as fh:
            for d, c, f in rows:
                fh.write(json.dumps({"dir": d, "cycle": c, "frame": f.hex()}) + "\n")


def read_record(path: Path) -> list:
    """The rows of a ``link.jsonl``: ``(dir, cycle, bytes)``; UserError naming
    the line that is not one."""
    out = []
    try:
        lines = Path(path).read_text(encoding="utf-8").splitlines()
    except OSError as e:
        raise UserError(f"--replay: cannot read {str(path)!r}: {e}") from None
    for i, line in enumerate(lines, 1):
        try:
            r = json.loads(line)
            d, c, f = r["dir"], r["cycle"], bytes.fromhex(r["frame"])
            if d not in ("rx", "tx") or not isinstance(c, int) or c < 0:
                raise ValueError
        except (ValueError, KeyError, TypeError):
            raise UserError(f"--replay: {str(path)!r} line {i}: expected "
                            '{"dir": "rx"|"tx", "cycle": N, "frame": HEX}, got '
                            f"{line[:80]!r}") from None
        out.append((d, c, f))
    return out


class Replay(LinkIO):
    """The frames of a record (``(cycle, bytes)``, in cycle order), each
    pushed at its cycle (a control-period boundary of the recorded run)."""

    def __init__(self, frames):
        super().__init__()
        self.pending = sorted(frames, key=lambda e: e[0])
        self.late = []

    def period(self, now: int) -> None:
        self.collect()
        while self.pending and self.pending[0][0] <= now:
            c, f = self.pending.pop(0)
            if c != now:                    # the run does not match its record
                self.late.append((c, now))
            self.deliver(f)

    def report(self) -> dict:
        return {**super().report(), "replayed": True, "not_at_recorded_cycle": len(self.late),
                "not_delivered": len(self.pending)}


#: the bridges of this process, whose sockets a forked child closes at once
_BRIDGES: "weakref.WeakSet[TcpBridge]" = weakref.WeakSet()


def _close_in_child() -> None:
    """A forked child (the run's figure workers) has no business with the
    link: without this its copies of the sockets would keep the port bound and
    a client's connection open after the run has ended."""
    for b in list(_BRIDGES):
        for s in (getattr(b, "server", None), getattr(b, "client", None)):
            if s is not None:
                s.close()


os.register_at_fork(after_in_child=_close_in_child)


class TcpBridge(LinkIO):
    """A TCP endpoint at ``(host, port)`` (port 0: any free one, see
    :attr:`address`), one client at a time."""

    def __init__(self, host: str, port: int, *, realtime: bool = False,
                 wait_client: float | None = None, on_listen=None):
        super().__init__()
        fam = socket.AF_INET6 if ":" in host else socket.AF_INET
        self.server = socket.socket(fam, socket.SOCK_STREAM)
        self.server.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)
        try:
            self.server.bind((host, port))
        except OSError as e:
            self.server.close()
            raise UserError(f"--listen {host}:{port}: cannot bind: {e.strerror}") from None
        self.server.listen(1)
        self.server.setblocking(False)
        self.address = self.server.getsockname()[:2]
        self.realtime = realtime
        self.wait_client = wait_client
        self.client = None
        self.buf = bytearray()
        self.inbox = []                     # whole frames not yet delivered
        self.events = []                    # (cycle, what) of the connections
        self.wall0 = None
        self.start_cycle = None
        self.on_listen = on_listen
        _BRIDGES.add(self)

    def attach(self, side, config):
        super().attach(side, config)
        if self.on_listen is not None:
            self.on_listen(self.address)
        if self.wait_client is not None:
            self.server.settimeout(self.wait_client)
            try:
                self._accept(self.server.accept())
            except (TimeoutError, socket.timeout):
                pass
            self.server.setblocking(False)
        self.wall0 = time.perf_counter()
        self.start_cycle = side.now()

    def _accept(self, pair):
        conn, peer = pair
        conn.setblocking(False)
        conn.setsockopt(socket.IPPROTO_TCP, socket.TCP_NODELAY, 1)
        self.client = conn
        self.buf.clear()
        self.events.append((self.side.now(), f"connected {peer[0]}:{peer[1]}"))

    def _drop(self, why):
        self.events.append((self.side.now(), f"closed: {why}"))
        try:
            self.client.close()
        finally:
            self.client = None
            # what TCP delivered before the end stays: the whole frames (a client's
            # last stop before it closes) are still delivered; a partial one is not
            self.buf.clear()

    def period(self, now: int) -> None:
        for f in self.collect():
            if self.client is not None:
                try:
                    self.client.sendall(f)
                except OSError as e:
                    self._drop(f"send: {e.strerror}")
        if self.client is None:
            try:
                self._accept(self.server.accept())
            except (BlockingIOError, InterruptedError):
                pass
        if self.client is not None:
            self._receive()
        if self.inbox and self.rx_free():
            self.deliver(self.inbox.pop(0))
        if self.realtime:
            ahead = (now - self.start_cycle) / self.clock_hz - (time.perf_counter() - self.wall0)
            if ahead > 0:
                time.sleep(ahead)

    def _receive(self):
        while True:
            try:
                data = self.client.recv(65536)
            except (BlockingIOError, InterruptedError):
                break
            except OSError as e:
                self._end(f"recv: {e.strerror}")
                return
            if not data:
                self._end("by the client")
                return
            self.buf += data
        self._frames()

    def _end(self, why):
        """The connection ended: its whole frames kept, then closed (unless the
        rest of the stream was out of step, which closes it)."""
        self._frames()
        if self.client is not None:
            self._drop(why)

    def _frames(self):
        """The whole frames of the bytes received, into the inbox."""
        try:
            self.inbox.extend(P.split(self.buf))
        except P.ProtocolError as e:
            # the stream is out of step: refuse it (an error frame) and close
            try:
                self.client.sendall(P.encode("error", e.seq, code=P.ERRORS[e.code], field="",
                                             message=str(e)[:200]))
            except OSError:
                pass
            self._drop(str(e))

    def close(self) -> None:
        if self.server is None:
            return
        # the last frames the firmware sent
        for f in self.collect():
            if self.client is not None:
                try:
                    self.client.sendall(f)
                except OSError:
                    break
        if self.client is not None:
            self._drop("end of the run")
        self.server.close()
        self.server = None

    def report(self) -> dict:
        return {**super().report(), "address": f"{self.address[0]}:{self.address[1]}",
                "connections": [list(e) for e in self.events],
                "not_delivered": len(self.inbox)}
