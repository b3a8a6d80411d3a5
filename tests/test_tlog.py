"""The .tlog relay (issue 13, point 2) on its own, over UDP loopback: both directions of a
``udpout`` vehicle connection are forwarded byte for byte and logged as pymavlink reads them;
a connection that is not UDP is not relayed.  (A whole flight's tlogs are checked in
test_flight_report.py.)"""

from __future__ import annotations

import socket
import time

import pytest

from pymavlink import mavutil
from pymavlink.dialects.v20 import ardupilotmega as mavlink

from gcs.link.link_adapter import LinkAdapter


def _packet(sysid: int, seq: int) -> bytes:
    mav = mavlink.MAVLink(None, srcSystem=sysid, srcComponent=1)
    mav.seq = seq
    return mav.heartbeat_encode(mavlink.MAV_TYPE_QUADROTOR, mavlink.MAV_AUTOPILOT_ARDUPILOTMEGA, 0, 4, 3).pack(mav)


def _recv(sock: socket.socket, timeout: float = 2.0) -> bytes:
    sock.settimeout(timeout)
    return sock.recvfrom(65535)[0]


def test_relay_forwards_both_ways_and_logs_every_packet(tmp_path):
    vehicle = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    vehicle.bind(("127.0.0.1", 0))
    relay = LinkAdapter(tmp_path)
    url = relay.add("v", 7, f"udpout://127.0.0.1:{vehicle.getsockname()[1]}")
    assert url is not None and url.startswith("udpin://127.0.0.1:")  # MAVSDK listens; the adapter knows its port
    assert relay.add("serial", 8, "serial:///dev/ttyUSB0:57600") is None
    relay.start()
    gcs = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)  # plays MAVSDK, on the port the adapter gave it
    gcs.bind(("127.0.0.1", int(url.rsplit(":", 1)[1])))
    relay_port = relay.legs[0].gcs_sock.getsockname()[1]
    stray = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)  # another program sending to the adapter's MAVSDK side
    try:
        stray.sendto(_packet(255, 99), ("127.0.0.1", relay_port))
        vehicle.settimeout(0.3)
        with pytest.raises(socket.timeout):
            vehicle.recvfrom(65535)  # never passed on to the vehicle
        vehicle.settimeout(None)
        sent_out = [_packet(255, i) for i in range(5)]
        sent_in = [_packet(7, i) for i in range(5)]
        got_out, got_in = [], []
        for out, inn in zip(sent_out, sent_in):
            gcs.sendto(out, ("127.0.0.1", relay_port))
            got_out.append(_recv(vehicle))
            vehicle.sendto(inn, ("127.0.0.1", relay.legs[0].vehicle_sock.getsockname()[1]))
            got_in.append(_recv(gcs))
        two = sent_in[0] + sent_in[1]  # two packets in one datagram are two tlog records
        vehicle.sendto(two, ("127.0.0.1", relay.legs[0].vehicle_sock.getsockname()[1]))
        assert _recv(gcs) == two
        time.sleep(0.3)
    finally:
        files = relay.stop()
        gcs.close()
        vehicle.close()
        stray.close()
    assert got_out == sent_out and got_in == sent_in  # byte for byte, both ways
    assert sum(files["v"]["stray_gcs"].values()) == 1  # counted, by its address
    assert files["v"]["packets"] == 12 and files["v"]["bad"] == 0
    conn = mavutil.mavlink_connection(str(tmp_path / "vehicle-7.tlog"))
    msgs = []
    while (m := conn.recv_match()) is not None:
        msgs.append(m)
    assert [m.get_srcSystem() for m in msgs] == [255, 7] * 5 + [7, 7]
    assert [m.get_msgbuf() for m in msgs[:10]] == [p for pair in zip(sent_out, sent_in) for p in pair]
    stamps = [m._timestamp for m in msgs]
    assert stamps == sorted(stamps) and abs(stamps[0] - time.time()) < 60
