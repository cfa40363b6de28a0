"""MAVLink 2 signing: the key file, the verifying parser, and a fleet that obeys only signed commands
(real processes, lockstep, MAVLink on loopback)."""

from __future__ import annotations

import os
import random
import socket
import subprocess
import sys
import time

import pytest

from gcs_tools.fleet.launcher import FleetProcesses, write_fleet_file
from gcs_tools.fleet.up import idle_scenario, start_fleet
from gcs_tools.station.ground_station import GroundStation
from heliform.config import ConfigError
from heliform.fleet import load_fleet
from heliform.mavlink import heliform_dialect as mavlink
from heliform.signing import (
    SigningKeyError,
    VerifyingParser,
    load_signing_key,
    sender_signing,
    verifier_signing,
    write_signing_key,
)
from tests.support import ROOT

M = mavlink
KEY = bytes(range(32))
OTHER_KEY = bytes(range(1, 33))


def signed_frames(key: bytes, count: int, timestamp_step: int = 1) -> list[bytes]:
    sender = M.MAVLink(None, srcSystem=255, srcComponent=190)
    sender_signing(sender, key)
    frames = []
    for k in range(count):
        frames.append(bytes(M.MAVLink_command_long_message(1, 1, M.MAV_CMD_COMPONENT_ARM_DISARM, 0, k % 2,
                                                           0, 0, 0, 0, 0, 0).pack(sender)))
        sender.signing.timestamp += timestamp_step - 1
    return frames


def accepted(parser, frame: bytes) -> bool:
    return [m.get_type() for m in parser.parse_buffer(frame) or []] == ["COMMAND_LONG"]


def verifier() -> VerifyingParser:
    parser = VerifyingParser(None)
    parser.signing = verifier_signing(KEY)
    parser.robust_parsing = True
    return parser


@pytest.mark.parametrize(("text", "words"), [
    ("abc", "64 hexadecimal characters, this file has 3"),
    ("zz" * 32, "hexadecimal (0-9, a-f)"),
])
def test_a_bad_key_file_is_refused_without_printing_what_is_in_it(tmp_path, text, words) -> None:
    path = tmp_path / "fleet.key"
    path.write_text(text)
    with pytest.raises(SigningKeyError) as info:
        load_signing_key(path)
    assert words in str(info.value) and str(path) in str(info.value) and text not in str(info.value)


def test_keygen_writes_a_private_key_file_once(tmp_path) -> None:
    path = write_signing_key(tmp_path / "keys" / "fleet.key")
    assert os.stat(path).st_mode & 0o777 == 0o600 and len(load_signing_key(path)) == 32
    with pytest.raises(FileExistsError):
        write_signing_key(path)


def test_a_fleet_file_naming_a_bad_key_file_is_refused_at_its_line(tmp_path) -> None:
    (tmp_path / "fleet.key").write_text("00")
    path = write_fleet_file(tmp_path / "fleet.toml", "paper")
    path.write_text(path.read_text().replace('bind_host = "127.0.0.1"', 'bind_host = "127.0.0.1"\n'
                                             'signing_key_file = "fleet.key"'))
    with pytest.raises(ConfigError) as info:
        load_fleet(path)
    assert info.value.field == "gcs.signing_key_file" and info.value.line is not None


def test_the_verifier_takes_signed_frames_once_and_refuses_unsigned_other_keys_and_replays() -> None:
    parser = verifier()
    first, second = signed_frames(KEY, 2)
    assert accepted(parser, first) and accepted(parser, second)
    assert not accepted(parser, first)  # a replay: its timestamp is not newer than the stream's
    unsigned = bytes(M.MAVLink_command_long_message(1, 1, 400, 0, 1, 0, 0, 0, 0, 0, 0).pack(M.MAVLink(None, 255, 190)))
    assert not accepted(parser, unsigned)
    assert not accepted(parser, signed_frames(OTHER_KEY, 1)[0])
    assert (parser.signing.goodsig_count, parser.signing.badsig_count, parser.signing.reject_count) == (2, 2, 3)


def test_a_forged_frame_from_the_future_does_not_lock_out_the_genuine_stream() -> None:
    genuine = signed_frames(KEY, 2)
    forged = bytearray(signed_frames(OTHER_KEY, 1, timestamp_step=1)[0])
    forged[-12:-6] = (2**47).to_bytes(6, "little")  # far in the future; its signature cannot match
    ours, pymavlinks = verifier(), M.MAVLink(None)
    pymavlinks.signing = verifier_signing(KEY)
    pymavlinks.robust_parsing = True
    for parser in (ours, pymavlinks):
        assert accepted(parser, genuine[0])
        assert not accepted(parser, bytes(forged))
    assert accepted(ours, genuine[1])
    assert not accepted(pymavlinks, genuine[1])  # why VerifyingParser exists: pymavlink stored the forged time


def test_a_signed_fleet_obeys_only_signed_commands_counts_the_rest_and_keeps_the_key_out_of_its_logs(
        tmp_path) -> None:
    offset = random.randrange(0, 900)
    ports = {"base_port": 18000 + offset, "zenoh_port": 19000 + offset, "gcs_port": 20000 + offset,
             "api_base_port": 23000 + offset}
    key_path = write_signing_key(tmp_path / "fleet.key")
    key = load_signing_key(key_path)
    scenario = idle_scenario(tmp_path / "idle1.toml", 1)
    fleet_path = write_fleet_file(tmp_path / "fleet.toml", str(scenario), name="signed", clock="lockstep", speed=1.0,
                                  **ports)
    fleet_path.write_text(fleet_path.read_text().replace('bind_host = "127.0.0.1"', 'bind_host = "127.0.0.1"\n'
                                                         'signing_key_file = "fleet.key"'))
    with FleetProcesses(tmp_path) as procs, \
            GroundStation(listen=("127.0.0.1", ports["gcs_port"]), signing_key=key) as gs:
        start_fleet(procs, load_fleet(fleet_path), fleet_path, ["--start", "ground"], [])
        assert gs.discover(90.0) == [1]
        vehicle = gs.vehicles[1]
        end = time.monotonic() + 90
        while time.monotonic() < end and vehicle.heartbeat.system_status != M.MAV_STATE_STANDBY:
            gs.pump(0.2)  # STANDBY: the plant link is up (before it, arming is refused)
        assert vehicle.heartbeat.system_status == M.MAV_STATE_STANDBY
        rogue = M.MAVLink(None, srcSystem=255, srcComponent=190)  # unsigned, as any GCS without the key
        wrong = M.MAVLink(None, srcSystem=255, srcComponent=190)
        sender_signing(wrong, OTHER_KEY)
        for mav in (rogue, wrong):
            for _ in range(3):
                gs.sock.sendto(M.MAVLink_command_long_message(1, 1, M.MAV_CMD_COMPONENT_ARM_DISARM, 0, 1, 0, 0, 0, 0,
                                                              0, 0).pack(mav), vehicle.address)
        gs.pump(1.5)
        assert not vehicle.armed
        [arm] = gs.action.arm([1])
        assert arm.accepted
        disarm_frame = bytes(M.MAVLink_command_long_message(1, 1, M.MAV_CMD_COMPONENT_ARM_DISARM, 0, 0, 0, 0, 0, 0,
                                                            0, 0).pack(gs.mav))
        gs.sock.sendto(disarm_frame, vehicle.address)
        end = time.monotonic() + 5
        while time.monotonic() < end and vehicle.armed:
            gs.pump(0.1)
        assert not vehicle.armed
        assert gs.action.arm([1])[0].accepted
        gs.pump(1.5)
        gs.sock.sendto(disarm_frame, vehicle.address)  # the recorded disarm, replayed
        gs.pump(1.5)
        assert vehicle.armed
        counted = {}

        def listener(msg) -> None:
            if msg.get_type() == "NAMED_VALUE_FLOAT" and msg.get_srcSystem() == 1:
                counted[msg.name] = msg.value

        gs.listeners.append(listener)
        end = time.monotonic() + 5
        while time.monotonic() < end and "SIGN_REF" not in counted:
            gs.pump(0.2)
        assert counted["SIGN_REF"] == 7  # 3 unsigned, 3 with another key, 1 replay
        assert any("signing on: refused 3 unsigned" in text for text in gs.texts_since(1, 0.0))
        api = f"127.0.0.1:{ports['api_base_port'] + 1}"  # heli-gcs on the vehicle's own API port
        heli_gcs = [sys.executable, "-m", "gcs_tools.cli.gcs", "--listen", api]
        plain = subprocess.run([*heli_gcs, "disarm", "--id", "1"], cwd=ROOT, capture_output=True, text=True,
                               timeout=60)
        assert plain.returncode == 3 and "no answer" in plain.stdout  # refused: unsigned
        run = subprocess.run([*heli_gcs, "--key", str(key_path), "disarm", "--id", "1"], cwd=ROOT,
                             capture_output=True, text=True, timeout=60)
        assert run.returncode == 0 and "vehicle 1: ACCEPTED" in run.stdout, run.stdout + run.stderr
    # the key is not a parameter (they are numbers: fcs.params.PARAMS) and no log line holds it
    for log in (tmp_path / "logs").iterdir():
        assert key.hex() not in log.read_text(errors="replace"), log.name


# -- replay across a restart: the verifier's timestamps survive a kill -9 -------------------------------------
_RECEIVER = """
import sys, time, select
from pathlib import Path
from fcs.gcs_link import GcsLink
link = GcsLink(1, "127.0.0.1", [], signing_key=bytes(range(32)), signing_state_path=Path(sys.argv[1]))
print(link.local_address[1], flush=True)
while True:
    select.select([link.sock], [], [], 0.5)
    for msg, _ in link.receive():
        print(msg.get_type(), int(msg.param1), flush=True)
"""


def _receiver(state: os.PathLike) -> subprocess.Popen:
    env = dict(os.environ, PYTHONPATH=str(ROOT))
    return subprocess.Popen([sys.executable, "-c", _RECEIVER, str(state)], stdout=subprocess.PIPE, text=True,
                            env=env, cwd=ROOT)


def _accepted(proc: subprocess.Popen, port: int, frames: list[bytes]) -> list[str]:
    """What the receiver accepted of ``frames``: it echoes each message; a closing probe marks the end."""
    probe = signed_frames(KEY, 1)[0]  # a fresh stream's frame, always accepted: "COMMAND_LONG 0"
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
        for frame in [*frames, probe]:
            s.sendto(frame, ("127.0.0.1", port))
    lines = []
    while True:
        line = proc.stdout.readline().strip()
        lines.append(line)
        if line == "COMMAND_LONG 0" and len(lines) > 0:
            return lines[:-1]


def test_signed_frames_replayed_after_a_kill_9_and_a_restart_are_refused(tmp_path) -> None:
    state = tmp_path / "params" / "signing_1.json"
    sender = M.MAVLink(None, srcSystem=255, srcComponent=190)
    sender_signing(sender, KEY, link_id=7)
    arm = bytes(M.MAVLink_command_long_message(1, 1, M.MAV_CMD_COMPONENT_ARM_DISARM, 0, 1, 0, 0, 0, 0, 0, 0)
                .pack(sender))
    takeoff = bytes(M.MAVLink_command_long_message(1, 1, M.MAV_CMD_NAV_TAKEOFF, 0, 1, 0, 0, 0, 0, 0, 10)
                    .pack(sender))
    first = _receiver(state)
    try:
        assert _accepted(first, int(first.stdout.readline()), [arm, takeoff]) == ["COMMAND_LONG 1", "COMMAND_LONG 1"]
    finally:
        first.kill()  # SIGKILL: no shutdown save
        first.wait()
    second = _receiver(state)
    try:
        assert _accepted(second, int(second.stdout.readline()), [arm, takeoff]) == []  # both replays refused
    finally:
        second.kill()
        second.wait()
    assert KEY.hex() not in state.read_text()


def test_a_signing_state_file_that_is_not_one_is_refused_by_name(tmp_path) -> None:
    from heliform.signing import SigningStateError, load_signing_state

    path = tmp_path / "signing_1.json"
    path.write_text("{not json")
    with pytest.raises(SigningStateError) as info:
        load_signing_state(path, verifier_signing(KEY))
    assert str(path) in str(info.value) and "remove it" in str(info.value)
