"""A ground station that reaches a fleet through its hub (the compose ``gcs`` service), as a
ground station on the Docker host reaches the published port: plain MAVLink 2 over UDP.

``python -m tests.support.remote_gcs --hub HOST:PORT --followers 1,2,3,4 --leader 100 --altitude 3``
registers with the hub (its HEARTBEAT), waits for the heartbeats of every follower and the
leader, arms and takes off every follower, waits until all are above 80 % of the altitude, and
prints one JSON object: the heartbeats (type, autopilot), the ACK results, the last altitudes,
the seconds each stage took, and ``ok``.
"""

from __future__ import annotations

import argparse
import json
import socket
import sys
import time

from pymavlink.dialects.v20 import common as mavlink


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser()
    parser.add_argument("--hub", required=True)
    parser.add_argument("--followers", required=True)
    parser.add_argument("--leader", type=int, default=100)
    parser.add_argument("--altitude", type=float, default=3.0)
    parser.add_argument("--timeout", type=float, default=90.0)
    args = parser.parse_args(argv)
    host, port = args.hub.rsplit(":", 1)
    hub = (host, int(port))
    followers = [int(s) for s in args.followers.split(",")]
    sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    sock.bind(("0.0.0.0", 0))
    sock.settimeout(0.05)
    mav = mavlink.MAVLink(None, srcSystem=255, srcComponent=190)
    parser_ = mavlink.MAVLink(None)
    parser_.robust_parsing = True
    beats: dict[int, object] = {}
    acks: dict[tuple[int, int], int] = {}
    z: dict[int, float] = {}
    last_beat = 0.0
    start = time.monotonic()
    stages: dict[str, float] = {}

    def pump(seconds: float) -> None:
        nonlocal last_beat
        end = time.monotonic() + seconds
        while time.monotonic() < end:
            if time.monotonic() - last_beat > 1.0:
                sock.sendto(mavlink.MAVLink_heartbeat_message(6, 8, 0, 0, 4, 3).pack(mav), hub)
                last_beat = time.monotonic()
            try:
                data = sock.recv(65536)
            except TimeoutError:
                continue
            for msg in parser_.parse_buffer(data) or []:
                kind, sid = msg.get_type(), msg.get_srcSystem()
                if kind == "HEARTBEAT" and msg.system_status != 0:
                    beats[sid] = msg
                elif kind == "COMMAND_ACK":
                    acks[(sid, msg.command)] = msg.result
                elif kind == "LOCAL_POSITION_NED":
                    z[sid] = msg.z

    def until(predicate, stage: str) -> bool:
        t0 = time.monotonic()
        while time.monotonic() - start < args.timeout:
            if predicate():
                stages[stage] = round(time.monotonic() - t0, 2)
                return True
            pump(0.1)
        return False

    def command(sid: int, cmd: int, *params: float) -> bool:
        values = [*params, *([0.0] * (7 - len(params)))]
        for _ in range(5):
            sock.sendto(mavlink.MAVLink_command_long_message(sid, 1, cmd, 0, *values).pack(mav), hub)
            t0 = time.monotonic()
            while time.monotonic() - t0 < 1.0:
                pump(0.05)
                if (sid, cmd) in acks:
                    return True
        return False

    ok = until(lambda: set(followers) | {args.leader} <= set(beats), "heartbeats")
    if ok:
        for sid in followers:
            ok = ok and command(sid, mavlink.MAV_CMD_COMPONENT_ARM_DISARM, 1)
            ok = ok and command(sid, mavlink.MAV_CMD_NAV_TAKEOFF, 0, 0, 0, 0, 0, 0, args.altitude)
        ok = ok and until(lambda: all(z.get(s, 0.0) < -0.8 * args.altitude for s in followers), "climb")
    print(json.dumps({
        "ok": bool(ok),
        "heartbeats": {str(s): {"type": m.type, "autopilot": m.autopilot} for s, m in sorted(beats.items())},
        "acks": {f"{s}/{c}": r for (s, c), r in sorted(acks.items())},
        "z": {str(s): v for s, v in sorted(z.items())},
        "stages_s": stages,
    }))
    return 0 if ok else 1


if __name__ == "__main__":
    sys.exit(main())
