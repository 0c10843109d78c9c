"""The ARIA client against peers that are not (good) robots: local TCP servers in the test.

Nothing listening, a silent listener, garbage, an HTTP server, and a fake robot that does the
handshake and then mixes damaged packets into its SIPs: each gives a clear error or counted
rejects within its deadline, never a crash or a hang.
"""

from __future__ import annotations

import contextlib
import os
import socket
import threading
import time
from collections.abc import Callable, Iterator

import pytest

from slave.aria import commands as c
from slave.aria.client import AriaClient
from slave.aria.connection import AriaConnection, LinkParams
from slave.aria.errors import AriaConnectError
from slave.aria.packet import HEADER, Packet, PacketReader, frame
from slave.aria.params import AriaParams
from tests.integration import amrisim
from tests.unit import aria_captures as cap

pytestmark = pytest.mark.integration

Script = Callable[[socket.socket, "FakePeer"], None]


class FakePeer:
    """A loopback TCP server that runs ``script`` on each connection it accepts."""

    def __init__(self, script: Script) -> None:
        self.script = script
        self.server = socket.create_server(("127.0.0.1", 0))
        self.endpoint = f"tcp/127.0.0.1:{self.server.getsockname()[1]}"
        self.received: list[Packet] = []
        self.stop = threading.Event()
        self.closed = threading.Event()
        self.thread = threading.Thread(target=self._serve, daemon=True)
        self.thread.start()

    def _serve(self) -> None:
        self.server.settimeout(0.1)
        while not self.stop.is_set():
            try:
                conn, _ = self.server.accept()
            except TimeoutError:
                continue
            with conn, contextlib.suppress(OSError):  # the client hung up
                self.script(conn, self)
            self.closed.set()

    def read(self, conn: socket.socket, reader: PacketReader, timeout: float) -> list[Packet]:
        conn.settimeout(timeout)
        try:
            data = conn.recv(4096)
        except TimeoutError:
            return []
        if not data:
            raise ConnectionResetError("client closed")
        got = reader.feed(data)
        self.received += got
        return got

    def close(self) -> None:
        self.stop.set()
        self.thread.join(5.0)
        self.server.close()


@pytest.fixture
def peer(request: pytest.FixtureRequest) -> Iterator[FakePeer]:
    p = FakePeer(request.param)
    yield p
    p.close()


def garbage(conn: socket.socket, peer: FakePeer) -> None:
    while not peer.stop.is_set():
        conn.sendall(os.urandom(256) + HEADER + b"\x10" + os.urandom(8))
        time.sleep(0.01)  # a stream's pace


def http(conn: socket.socket, peer: FakePeer) -> None:
    conn.recv(1024)
    conn.sendall(b"HTTP/1.1 400 Bad Request\r\nContent-Length: 0\r\nConnection: close\r\n\r\n")


def silent(conn: socket.socket, peer: FakePeer) -> None:
    while not peer.stop.is_set() and conn.recv(1024):
        pass


DAMAGE = [
    os.urandom(40),  # garbage
    cap.SIP_MOVING[:-1] + b"\x00",  # bad checksum
    cap.SIP_MOVING[:30],  # truncated: the next packet starts inside it
    HEADER + b"\xff\x32",  # an impossible length byte
    frame(b"\x32\x01\x02"),  # a SIP with a valid checksum but 2 data bytes
    frame(b"\x99hello"),  # an id nobody asked for
]


def robot(conn: socket.socket, peer: FakePeer) -> None:
    """SYNC echoes, CONFIG, then a SIP every 20 ms with damage between them."""
    reader, opened, k = PacketReader(), False, 0
    while not peer.stop.is_set():
        for p in peer.read(conn, reader, 0.02):
            if p.id in (0, 1) and not opened:
                conn.sendall(c.bare(p.id))
            elif p.id == 2 and not opened:
                conn.sendall(cap.SYNC2_ECHO)
                opened = True
            elif p.id == c.Cmd.CONFIG:
                conn.sendall(cap.CONFIG)
            elif p.id == c.Cmd.CLOSE and opened:
                return
        if opened:
            conn.sendall(DAMAGE[k % len(DAMAGE)] + cap.SIP_MOVING)
            k += 1


def test_nothing_listening_is_a_clear_error_within_the_deadline(closed_port: int) -> None:
    ep = f"tcp/127.0.0.1:{closed_port}"
    t0 = time.monotonic()
    with pytest.raises(AriaConnectError, match=f"nothing listens at {ep}"):
        AriaClient.connect(ep, deadline=2.0)
    assert time.monotonic() - t0 < 2.0 + 1.0


def test_closing_a_connection_whose_robot_is_gone_ends_its_retries_at_once(
    closed_port: int,
) -> None:
    """Nothing listens and the connect deadline is long: close() must not wait it out (the
    supervisor slept through refused connections, so a slave whose AMRISim had died took
    5.5 s to stop on SIGTERM and was killed by its tests' 5 s grace)."""
    ep = f"tcp/127.0.0.1:{closed_port}"
    conn = AriaConnection(ep, link=LinkParams(connect_timeout=600.0))
    assert not conn.wait_generation(0, 0.3)  # retrying refused connections meanwhile
    conn.close()  # joins the supervisor for at most sync_timeout + 5 s
    assert not conn._thread.is_alive(), "the supervisor still retries after close()"
    assert not conn.link_up and conn.generation == 0


@pytest.mark.parametrize("peer", [silent], indirect=True)
def test_a_listener_that_never_answers_times_out_naming_the_endpoint(peer: FakePeer) -> None:
    t0 = time.monotonic()
    with pytest.raises(AriaConnectError, match="did not answer SYNC0 \\(no bytes at all\\)") as e:
        AriaClient.connect(peer.endpoint, deadline=2.0)
    assert peer.endpoint in str(e.value)
    assert 1.5 < time.monotonic() - t0 < 2.0 + 1.5


@pytest.mark.parametrize("peer", [garbage], indirect=True)
def test_a_peer_sending_garbage_is_refused_with_its_rejects_counted(peer: FakePeer) -> None:
    t0 = time.monotonic()
    with pytest.raises(AriaConnectError, match="did not complete the SYNC handshake") as e:
        AriaClient.connect(peer.endpoint, deadline=2.0)
    assert "'garbage'" in str(e.value) and "'bad_checksum'" in str(e.value)
    assert time.monotonic() - t0 < 2.0 + 1.5


@pytest.mark.parametrize("peer", [http], indirect=True)
def test_an_http_server_is_refused_saying_what_it_sent(peer: FakePeer) -> None:
    with pytest.raises(AriaConnectError, match="closed by the robot") as e:
        AriaClient.connect(peer.endpoint, deadline=5.0)
    assert "HTTP/1.1 400" in str(e.value) and "is this an ARIA robot?" in str(e.value)


@pytest.mark.parametrize("peer", [robot], indirect=True)
def test_damaged_packets_between_sips_are_counted_and_the_sips_still_read(
    peer: FakePeer,
) -> None:
    with AriaClient.connect(peer.endpoint, AriaParams(sim_laser=False), deadline=5.0) as cl:
        assert cl.identity.name == "AMRISim" and cl.config is not None
        st = cl.wait_status(3 * len(DAMAGE), 10.0)
        assert st is not None and cl.alive
        assert (st.sip.x_raw, st.sip.left) == (326, 0.237)
        n = cl.counters()
        for reason in ("garbage", "bad_checksum", "truncated", "bad_length", "0x32_short"):
            assert n.get(f"reject_{reason}", 0) >= 1, (reason, n)
        assert n["ignored_0x99"] >= 1
    # close() told the robot: VEL 0, RVEL 0, STOP, CLOSE, in this order, last.
    assert peer.closed.wait(5.0)
    assert [p.id for p in peer.received[-4:]] == [
        c.Cmd.VEL,
        c.Cmd.RVEL,
        c.Cmd.STOP,
        c.Cmd.CLOSE,
    ]
    assert peer.received[-4].data == c.int_arg(0)


@pytest.mark.parametrize("peer", [http], indirect=True)
def test_a_connection_to_a_non_robot_stays_down_and_counts_its_attempts(
    peer: FakePeer,
) -> None:
    link = LinkParams(connect_timeout=1.0, backoff_min=0.05, backoff_max=0.2)
    with AriaConnection(peer.endpoint, link=link) as conn:
        assert not conn.wait_generation(0, 1.5)
        assert not conn.link_up and conn.generation == 0
        assert not conn.command(0.5, 0.0) and conn.dropped_commands == 1
        assert conn.latest().status is None
    assert conn.failures.snapshot()["connect"] >= 2
    assert conn.counters()["link_connect"] >= 2 and conn.counters()["dropped_commands"] == 1


def test_without_amrisim_a_test_is_skipped_saying_how_to_get_it_but_fails_under_ci(
    monkeypatch: pytest.MonkeyPatch,
) -> None:
    monkeypatch.delenv("CI", raising=False)
    with pytest.raises(pytest.skip.Exception, match="set AMRISIM_BIN to the binary"):
        amrisim.missing("stock")
    monkeypatch.setenv("CI", "true")
    with pytest.raises(pytest.fail.Exception, match="AMRISim-sip20 on PATH"):
        amrisim.missing("sip20")
