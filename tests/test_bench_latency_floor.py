"""scripts/bench_latency.py's I/O floor does the I/O a daemon of a swarm must do: its process
answers each tick of telemetry with a setpoint stamped with that tick, and sends its member state
to every peer as the wire's CT_MEMBER_STATE; a peer's state it receives does not stop it."""

import select
import socket
import subprocess
import sys
from pathlib import Path

from pymavlink.dialects.v20 import common as ml

from cloudtrack.mavio.codec import MavCodec
from cloudtrack.mavio.dialects import load as load_dialect
from companion.swarm.wire import BusDecoder

SCRIPT = Path(__file__).resolve().parent.parent / "scripts" / "bench_latency.py"
HOST = "127.0.0.1"


def _socket() -> socket.socket:
    s = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    s.bind((HOST, 0))
    return s


def _free_port() -> int:
    with _socket() as s:
        return s.getsockname()[1]


def _receive(sock: socket.socket, codec: MavCodec, kind: str, timeout_s: float = 20.0) -> list:
    """The messages of the first datagram on `sock` that holds a `kind` (the process's start
    is what the timeout waits for)."""
    while True:
        ready, _, _ = select.select([sock], [], [], timeout_s)
        assert ready, f"no {kind} within {timeout_s} s"
        msgs = codec.decode(sock.recv(65536))
        if any(m.get_type() == kind for m in msgs):
            return msgs


def test_the_io_floor_answers_each_tick_and_sends_its_state_to_every_peer():
    m = load_dialect()
    vehicle, peers = _socket(), [_socket(), _socket()]
    vehicle_port, bus_port = _free_port(), _free_port()
    proc = subprocess.Popen([sys.executable, str(SCRIPT), "--io-echo", str(vehicle_port), str(bus_port)]
                            + [str(p.getsockname()[1]) for p in peers])
    try:
        mav = ml.MAVLink(None, srcSystem=1, srcComponent=1)
        codec = MavCodec(2, 191, dialect=m)
        peer_state = codec.encode(m.MAVLink_ct_member_state_message(
            0, [1.0, 2.0, 3.0], [16.0, 0.0, 0.0], [0.0, 0.0, 0.0], 5.0, 0.0, 0, 0, 0))
        for t_ms in (20, 40):
            # a peer's state first (before the process is up it is lost; after, decoded and kept going)
            peers[0].sendto(peer_state, (HOST, bus_port))
            tick = [ml.MAVLink_attitude_quaternion_message(t_ms, 1.0, 0, 0, 0, 0, 0, 0),
                    ml.MAVLink_local_position_ned_message(t_ms, 0.0, 0.0, -100.0, 16.0, 0, 0)]
            replies = []
            while not replies:  # the process may not be listening yet: send the tick again
                vehicle.sendto(b"".join(x.pack(mav) for x in tick), (HOST, vehicle_port))
                ready, _, _ = select.select([vehicle], [], [], 1.0)
                if ready:
                    replies = [x for x in codec.decode(vehicle.recv(65536))
                               if x.get_type() == "SET_ATTITUDE_TARGET" and x.time_boot_ms == t_ms]
                assert proc.poll() is None, "the I/O floor exited"
            for peer in peers:
                members, _ = BusDecoder().decode(_receive(peer, codec, "CT_MEMBER_STATE"))
                assert len(members) == 1 and members[0].sysid == 1
    finally:
        proc.kill()
        proc.wait()
        for s in (vehicle, *peers):
            s.close()
