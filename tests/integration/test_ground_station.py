"""The ground station's request discipline (gcs_tools.station.ground_station), against a scripted vehicle socket."""

from __future__ import annotations

import socket
import threading

from gcs_tools.station.ground_station import GroundStation
from heliform.mavlink import heliform_dialect as mavlink

M = mavlink

VEHICLE = 7


def test_what_waited_in_the_socket_is_handled_before_a_command_and_never_taken_for_its_answer() -> None:
    """A refusal and its reason left over from before (a buffer nobody read) must not answer a
    new command: the station drains its socket first; the vehicle's fresh ACCEPTED counts."""
    with GroundStation(("127.0.0.1", 0)) as gs, socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as vehicle:
        vehicle.bind(("127.0.0.1", 0))
        vehicle.settimeout(2.0)
        mav = M.MAVLink(None, srcSystem=VEHICLE, srcComponent=1)
        station = gs.sock.getsockname()
        beat = M.MAVLink_heartbeat_message(M.MAV_TYPE_HELICOPTER, M.MAV_AUTOPILOT_GENERIC, 0, 0, 3, 3)
        vehicle.sendto(beat.pack(mav), station)
        gs.pump(0.2)
        assert VEHICLE in gs.vehicles
        stale = [M.MAVLink_statustext_message(M.MAV_SEVERITY_WARNING, b"an old refusal"),
                 M.MAVLink_command_ack_message(M.MAV_CMD_NAV_LAND, M.MAV_RESULT_DENIED, 0, 0, 255, 190)]
        for msg in [*stale, *[beat] * 300]:
            vehicle.sendto(msg.pack(mav), station)

        def answer() -> None:
            parser = M.MAVLink(None)
            while True:
                data, address = vehicle.recvfrom(65536)
                for msg in parser.parse_buffer(data) or []:
                    if msg.get_type() == "COMMAND_LONG":
                        vehicle.sendto(M.MAVLink_command_ack_message(
                            msg.command, M.MAV_RESULT_ACCEPTED, 0, 0, 255, 190).pack(mav), address)
                        return

        responder = threading.Thread(target=answer, daemon=True)
        responder.start()
        answers = gs.action.land([VEHICLE])
        responder.join(2.0)
    got = [(a.system_id, a.accepted, a.result, a.text) for a in answers]
    assert got == [(VEHICLE, True, M.MAV_RESULT_ACCEPTED, "")]


def test_a_torn_datagram_from_a_vehicle_costs_only_itself_and_its_next_heartbeat_is_heard() -> None:
    """A datagram holds whole frames: the bytes of a frame cut short must not swallow the
    vehicle's next datagram (its HEARTBEAT)."""
    with GroundStation(("127.0.0.1", 0)) as gs, socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as vehicle:
        mav = M.MAVLink(None, srcSystem=VEHICLE, srcComponent=1)
        station = gs.sock.getsockname()
        beat = M.MAVLink_heartbeat_message(M.MAV_TYPE_HELICOPTER, M.MAV_AUTOPILOT_GENERIC, 0, 0, 3, 3)
        vehicle.sendto(M.MAVLink_statustext_message(M.MAV_SEVERITY_INFO, b"cut short").pack(mav)[:14], station)
        vehicle.sendto(beat.pack(mav), station)
        gs.pump(0.3)
        assert VEHICLE in gs.vehicles and gs.vehicles[VEHICLE].heartbeat is not None
        assert gs.malformed == 1
