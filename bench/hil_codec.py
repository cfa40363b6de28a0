"""Benchmark of the message codecs on the lockstep's path: microseconds per call.

Usage::

    python bench/hil_codec.py [--json]

Per exchange the world encodes an ``ODOMETRY`` per vehicle (and at their rates
``HIL_SENSOR``, ``HIL_GPS``, ``HIL_STATE_QUATERNION``), each controller parses it and encodes
its ``HIL_ACTUATOR_CONTROLS``, the world parses those; at the outer ticks each follower encodes
its neighbour sample and decodes its neighbours' (``fcs.state_codec``). Best of 5 repeats of
5000 calls, one process, warm.
"""

from __future__ import annotations

import argparse
import json
import sys

from pymavlink.dialects.v20 import common as mavlink
from timing import best_us_per_call  # bench/timing.py (bench/ is on sys.path when run)

from fcs.state_codec import decode, encode_vehicle
from heliform.hil import decode_actuator_controls, decode_odometry, encode_actuator_controls, encode_odometry
from heliform.link.counters import LinkCounters
from heliform.link.frames import FrameReader
from sitl.hil_messages import Home, encode_hil_sensor

X = [1.0, -2.0, -10.0, 0.1, 0.2, -0.1, 0.01, -0.02, 0.5, 0.001, 0.002, -0.003]


def blocks() -> list[dict]:
    """Microseconds per call of each codec step."""
    import numpy as np

    mav = mavlink.MAVLink(None, 1, 1)
    reader = FrameReader(LinkCounters())
    odometry = encode_odometry(mav, 5000, X)
    controls = encode_actuator_controls(mav, 5000, [0.5, 0.1, -0.1, 0.05], 0)
    scratch = np.zeros((3, 3))
    home = Home(47.4, 8.5, 488.0)
    fields = np.arange(9, dtype=float)
    sample = encode_vehicle(3, 7, 5000, fields)

    def parse_odometry() -> None:
        for _msgid, _sysid, _compid, payload in reader.feed(odometry):
            decode_odometry(payload)

    def parse_controls() -> None:
        for _msgid, _sysid, _compid, payload in reader.feed(controls):
            decode_actuator_controls(payload)

    return [
        {"block": "world: encode ODOMETRY", "us_per_call": best_us_per_call(lambda: encode_odometry(mav, 5000, X))},
        {"block": "world: encode HIL_SENSOR", "us_per_call": best_us_per_call(
            lambda: encode_hil_sensor(mav, 5000, X, [0.0, 0.0, 0.0], home, 9.81, scratch))},
        {"block": "controller: parse + decode ODOMETRY", "us_per_call": best_us_per_call(parse_odometry)},
        {"block": "controller: encode HIL_ACTUATOR_CONTROLS", "us_per_call": best_us_per_call(
            lambda: encode_actuator_controls(mav, 5000, [0.5, 0.1, -0.1, 0.05], 0))},
        {"block": "world: parse + decode HIL_ACTUATOR_CONTROLS", "us_per_call": best_us_per_call(parse_controls)},
        {"block": "controller: encode neighbour sample (Zenoh payload)", "us_per_call": best_us_per_call(
            lambda: encode_vehicle(3, 7, 5000, fields))},
        {"block": "controller: decode + validate neighbour sample", "us_per_call": best_us_per_call(
            lambda: decode(sample, key_sender=3))},
    ]


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--json", action="store_true")
    args = parser.parse_args(argv)
    result = {"blocks": blocks()}
    if args.json:
        print(json.dumps(result, indent=1))
    else:
        for b in result["blocks"]:
            print(f"{b['block']:55s} {b['us_per_call']:6.2f} us")
    return 0


if __name__ == "__main__":
    sys.exit(main())
