"""The web view without a browser or a fleet: frames (gcs_tools.web.fleet_view), the replay of a
recorded run (gcs_tools.web.replay) from tlogs written here, and the HTTP server (gcs_tools.web.server)
with a fake vehicle on loopback that answers commands."""

from __future__ import annotations

import http.client
import json
import math
import re
import socket
import struct
import subprocess
import sys
import threading
import time
from pathlib import Path

import numpy as np
import pytest

from gcs_tools.station.ground_station import GroundStation, VehicleState
from gcs_tools.web.fleet_view import FENCE_PARAMS, ErrorHistory, build_frame, heading_deg, vehicle_view
from gcs_tools.web.replay import NpzReplay, ReplayError, TlogReplay, load_replay
from gcs_tools.web.server import LiveSource, ReplaySource, WebView, to_json
from heliform.mavlink import heliform_dialect as mavlink
from heliform.protocol import Mode
from heliform.px4_mode import custom_mode

M = mavlink
ROOT = Path(__file__).resolve().parents[2]
ARMED = M.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED | M.MAV_MODE_FLAG_SAFETY_ARMED


def heartbeat(mode: Mode = Mode.HOLD, follower: bool = True, armed: bool = True):
    return M.MAVLink_heartbeat_message(M.MAV_TYPE_HELICOPTER if follower else M.MAV_TYPE_GENERIC,
                                       M.MAV_AUTOPILOT_PX4, ARMED if armed else M.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED,
                                       custom_mode(mode), M.MAV_STATE_ACTIVE if armed else M.MAV_STATE_STANDBY, 3)


def formation_status(t_s: float, error_m: float, slot=(0.0, 4.0, 0.0), neighbours: int = 1, flags: int = 24):
    return M.MAVLink_heliform_formation_status_message(
        round(t_s * 1e6), 0, 0, 0, error_m, 0.01, 0.1, 0.2, *slot, 0b1, 40, flags, neighbours, 1, int(Mode.FORMATION))


def follower_state(sysid: int = 1, age_s: float = 0.5, now: float = 100.0, silent_s: float | None = None
                   ) -> VehicleState:
    """A follower whose heartbeat is ``age_s`` old and whose last message ``silent_s`` (default: the heartbeat)."""
    v = VehicleState(sysid)
    v.heartbeat, v.heartbeat_wall = heartbeat(), now - age_s
    v.last_wall = now - (age_s if silent_s is None else silent_s)
    v.position_ned_m, v.velocity_ned_mps = [1.0, 2.0, -5.0], [0.0, 0.5, 0.0]
    v.attitude_rad = [0.0, 0.0, -math.pi / 2]
    v.formation = formation_status(10.0, 0.25, slot=(0.0, 4.0, 1.0), neighbours=2)
    return v


def leader_row(position=(10.0, 0.0, -10.0)) -> dict:
    return {"id": 100, "kind": "leader", "mode": "LEADER", "armed": False, "position_ned_m": list(position),
            "link": {"heartbeat_age_s": 0.2, "lost": False}}


# -- frames ------------------------------------------------------------------------------------------
def test_the_heading_is_the_yaw_in_degrees_clockwise_from_north_in_0_to_360() -> None:
    assert heading_deg([0.0, 0.0, -math.pi / 2]) == 270.0
    assert heading_deg([0.1, 0.2, math.pi / 4]) == 45.0
    assert heading_deg(None) is None
    assert heading_deg([0.0, 0.0, math.nan]) is None


def test_a_vehicle_s_slot_is_placed_at_the_leader_s_position_plus_its_offset() -> None:
    row = follower_state().snapshot(now=100.0)
    view = vehicle_view(row, [10.0, 0.0, -10.0])
    assert view["slot_ned_m"] == [0.0, 4.0, 1.0]
    assert view["slot_position_ned_m"] == [10.0, 4.0, -9.0]
    assert view["heading_deg"] == 270.0
    assert view["formation_error_m"] == 0.25 and view["neighbours"] == 2
    assert view["neighbours_fresh"] is True and view["leader_heard"] is True  # flags 8 | 16
    assert view["mode"] == "HOLD" and view["armed"] is True and view["lost"] is False


def test_a_vehicle_silent_for_3_s_or_whose_heartbeat_is_older_than_4_5_s_is_lost_in_the_frame() -> None:
    rows = [follower_state(1, age_s=2.9, silent_s=0.05).snapshot(now=100.0),  # heard: streams go on
            follower_state(2, age_s=3.6, silent_s=3.2).snapshot(now=100.0),  # silent 3.2 s
            follower_state(3, age_s=4.6, silent_s=0.05).snapshot(now=100.0),  # streams, but no heartbeat for 4.6 s
            leader_row()]
    frame = build_frame(rows, 12.0, "udp 127.0.0.1:14550", seq=3)
    assert [v["lost"] for v in frame["vehicles"]] == [False, True, True]
    assert frame["vehicles"][1]["heartbeat_age_s"] == pytest.approx(3.6)
    assert frame["vehicles"][1]["last_message_age_s"] == pytest.approx(3.2)
    assert frame["heard"] is True and frame["message"] is None
    assert frame["counts"] == {"followers": 3, "lost": 2, "armed": 3}
    assert frame["leader"]["id"] == 100 and frame["seq"] == 3 and frame["t_s"] == 12.0


def test_with_no_vehicle_heard_the_frame_carries_the_banner_naming_the_address() -> None:
    frame = build_frame([], 7.0, "udp 127.0.0.1:14550", quiet_s=7.0)
    assert frame["heard"] is False and frame["vehicles"] == [] and frame["leader"] is None
    assert frame["message"].startswith("No vehicle heard on udp 127.0.0.1:14550 for 7 s")
    gone = build_frame([follower_state(1, age_s=9.0).snapshot(now=100.0)], 30.0, "udp 127.0.0.1:14550")
    assert gone["heard"] is False
    assert gone["message"] == "No vehicle heard on udp 127.0.0.1:14550 for 9 s: all 1 nodes heard before are lost"


def test_the_error_history_keeps_the_last_60_s_of_each_heard_vehicle() -> None:
    history = ErrorHistory(60.0)
    for k in range(100):
        rows = [follower_state(1).snapshot(now=100.0), follower_state(2, age_s=6.0).snapshot(now=100.0)]
        history.add(build_frame(rows, float(k), "x"))
    series = history.series()
    assert list(series) == ["1"]  # vehicle 2 is lost: not charted
    assert series["1"][0] == [39.0, 0.25] and series["1"][-1] == [99.0, 0.25] and len(series["1"]) == 61


def test_frames_become_json_with_null_for_nan_which_browsers_cannot_parse_and_numpy_numbers_as_numbers() -> None:
    text = to_json({"a": math.nan, "b": [1.5, math.inf], "c": {"d": -math.inf}})
    assert json.loads(text) == {"a": None, "b": [1.5, None], "c": {"d": None}}
    values = [np.float64(2.5), np.bool_(True), np.int64(3), np.float32(np.nan)]
    assert json.loads(to_json(values)) == [2.5, True, 3, None]


# -- replay of a run written here ----------------------------------------------------------------------
def write_tlog(path: Path, entries: list[tuple[float, int, object]]) -> None:
    """A .tlog: (receive wall time s, system id, message) per entry, in the hub's format."""
    path.parent.mkdir(parents=True, exist_ok=True)
    links: dict[int, M.MAVLink] = {}
    with open(path, "wb") as f:
        for wall_s, sysid, msg in sorted(entries, key=lambda e: e[0]):
            mav = links.setdefault(sysid, M.MAVLink(None, srcSystem=sysid, srcComponent=1))
            f.write(struct.pack(">Q", round((1.7e9 + wall_s) * 1e6)) + msg.pack(mav))


def make_run(run: Path, stop_2_at_s: float = 5.0, end_s: float = 12.0) -> Path:
    """Two followers flying north at 1 m/s (vehicle 2 goes silent at ``stop_2_at_s``) and the
    leader; link time = wall time + 100 s (the clocks differ, as in a lockstep run)."""
    for sysid in (1, 2):
        entries = []
        for k in range(int(end_s * 10) + 1):
            t = k / 10
            if sysid == 2 and t > stop_2_at_s:
                break
            link_ms = round((t + 100.0) * 1000)
            entries.append((t, sysid, M.MAVLink_local_position_ned_message(link_ms, t, 4.0 * sysid, -5.0, 1, 0, 0)))
            entries.append((t, sysid, M.MAVLink_attitude_message(link_ms, 0, 0, math.pi / 2, 0, 0, 0)))
            if k % 4 == 0:
                entries.append((t, sysid, formation_status(t + 100.0, 1.0 / (1.0 + t), slot=(0.0, 4.0 * sysid, 0.0))))
            if k % 10 == 5:
                entries.append((t + 0.001, sysid, heartbeat(Mode.FORMATION)))
        write_tlog(run / "tlogs" / f"vehicle_{sysid}.tlog", entries)
    leader = []
    for k in range(int(end_s * 10) + 1):
        t = k / 10
        leader.append((t, 100, M.MAVLink_local_position_ned_message(round((t + 100.0) * 1000), t, 0, -5.0, 1, 0, 0)))
        if k % 10 == 0:
            leader.append((t, 100, heartbeat(follower=False)))
    write_tlog(run / "tlogs" / "leader_100.tlog", leader)
    write_tlog(run / "tlogs" / "world_250.tlog", [])
    return run


def test_a_tlog_replay_runs_on_the_link_clock_and_moves_the_vehicles_as_recorded(tmp_path) -> None:
    replay = load_replay(make_run(tmp_path / "run"))
    assert isinstance(replay, TlogReplay)
    assert (replay.t_start_s, replay.t_end_s) == (pytest.approx(100.0), pytest.approx(112.0))
    assert replay.followers == [1, 2] and replay.info()["leader"] == 100
    early, late = replay.frame_at(101.0), replay.frame_at(104.0)
    assert early["t_s"] == 101.0 and early["link_time_s"] == 101.0
    assert [v["id"] for v in late["vehicles"]] == [1, 2]
    north = {v["id"]: v["position_ned_m"][0] for v in late["vehicles"]}
    assert north == {1: pytest.approx(4.0), 2: pytest.approx(4.0)}  # 1 m/s for 4 s
    assert early["vehicles"][0]["position_ned_m"][0] == pytest.approx(1.0)
    v1 = late["vehicles"][0]
    assert v1["heading_deg"] == 90.0 and v1["mode"] == "FORMATION"
    assert v1["slot_position_ned_m"] == [pytest.approx(4.0), pytest.approx(4.0), pytest.approx(-5.0)]
    assert late["leader"]["position_ned_m"][0] == pytest.approx(4.0)


def test_a_vehicle_that_fell_silent_mid_run_is_lost_in_the_replay_3_s_of_link_time_after_its_last_message(
        tmp_path) -> None:
    replay = load_replay(make_run(tmp_path / "run", stop_2_at_s=5.0))
    # vehicle 2's last message: 105.0 s; its last heartbeat: wall 4.501 s -> the link time of its last
    # timed message before it, 104.5 s
    assert [v["lost"] for v in replay.frame_at(107.9)["vehicles"]] == [False, False]
    frame = replay.frame_at(108.2)
    assert [v["lost"] for v in frame["vehicles"]] == [False, True]
    assert frame["vehicles"][1]["last_message_age_s"] == pytest.approx(3.2)
    assert frame["vehicles"][1]["heartbeat_age_s"] == pytest.approx(3.7)
    assert frame["vehicles"][1]["position_ned_m"][0] == pytest.approx(5.0)  # where it was last heard
    assert frame["counts"]["lost"] == 1 and frame["heard"] is True


def test_the_replay_s_error_series_is_each_follower_s_formation_status(tmp_path) -> None:
    series = load_replay(make_run(tmp_path / "run")).error_series()
    assert sorted(series) == ["1", "2"]
    assert len(series["1"]) == 31 and len(series["2"]) == 13  # 2.5 Hz for 12 s; vehicle 2 until 5 s
    assert series["1"][0] == [100.0, 1.0] and series["1"][10] == [104.0, 0.2]
    short = load_replay(make_run(tmp_path / "run2")).error_series(max_points=5)
    assert [p[0] for p in short["1"]] == [100.0, 103.2, 106.0, 108.8, 112.0]


def test_an_in_process_run_s_timeseries_replays_with_its_true_states(tmp_path) -> None:
    t = np.arange(0.0, 10.0, 0.5)
    p = np.zeros((len(t), 3, 3))
    p[:, :, 0] = t[:, None]  # north at 1 m/s
    leader = np.zeros((len(t), 9))
    leader[:, 0] = t
    np.savez(tmp_path / "timeseries.npz", t=t, p_ned=p, euler=np.zeros_like(p), delta=np.ones_like(p), leader=leader,
             formation_error=np.full((len(t), 3), 0.1))
    replay = load_replay(tmp_path)
    assert isinstance(replay, NpzReplay) and replay.followers == [1, 2, 3]
    frame = replay.frame_at(4.2)
    assert [v["position_ned_m"][0] for v in frame["vehicles"]] == [4.0, 4.0, 4.0]
    assert frame["vehicles"][0]["slot_position_ned_m"] == [5.0, 1.0, 1.0]
    assert frame["leader"]["position_ned_m"] == [4.0, 0.0, 0.0]
    assert len(replay.error_series()["3"]) == 20


def param_value(name: str, value: float, index: int = 0):
    return M.MAVLink_param_value_message(name.encode(), value, M.MAV_PARAM_TYPE_REAL32, 5, index)


def test_a_tlog_replay_shows_the_fence_the_record_heard_from_its_time_on_and_unknown_before(tmp_path) -> None:
    run = make_run(tmp_path / "run")
    path = run / "tlogs" / "vehicle_1.tlog"
    entries = [(2.05, 1, param_value("GF_MAX_HOR_DIST", 30.0)), (2.05, 1, param_value("GF_ALT_MIN", 1.0)),
               (2.05, 1, param_value("GF_ALT_MAX", 120.0)), (6.05, 1, param_value("GF_MAX_HOR_DIST", 3.0))]
    with open(path, "ab") as f:  # answers to a ground station's reads, and a write at 6 s, as a relaying hub records
        mav = M.MAVLink(None, srcSystem=1, srcComponent=1)
        for wall_s, _, msg in entries:
            f.write(struct.pack(">Q", round((1.7e9 + wall_s) * 1e6)) + msg.pack(mav))
    replay = load_replay(run)
    before, heard, changed = replay.frame_at(101.0), replay.frame_at(104.0), replay.frame_at(107.0)
    assert before["vehicles"][0]["fence"] is None and before["vehicles"][0]["fence_status"] == "unknown"
    assert heard["vehicles"][0]["fence"] == {"alt_min_m": 1.0, "alt_max_m": 120.0, "max_hor_dist_m": 30.0,
                                             "min_sep_m": None, "action": None}
    assert heard["vehicles"][0]["fence_status"] == "inside"  # 4 m north, 4 m east
    assert changed["vehicles"][0]["fence"]["max_hor_dist_m"] == 3.0  # the write at wall 6.05 s = link 106.0 s
    assert changed["vehicles"][0]["fence_status"] == "breach"
    assert changed["vehicles"][0]["fence_reason"] == "8.1 m from home beyond GF_MAX_HOR_DIST 3 m"  # (7, 4)
    assert changed["vehicles"][1]["fence"] is None  # vehicle 2's record holds no GF_*: unknown, not assumed
    assert changed["leader"]["fence"] is None


def test_an_in_process_run_s_fence_is_unknown(tmp_path) -> None:
    t = np.arange(0.0, 2.0, 0.5)
    np.savez(tmp_path / "timeseries.npz", t=t, p_ned=np.zeros((len(t), 2, 3)))
    frame = load_replay(tmp_path).frame_at(1.0)
    assert [v["fence_status"] for v in frame["vehicles"]] == ["unknown", "unknown"]


def test_a_path_that_is_not_a_run_cannot_be_replayed_and_the_error_names_it(tmp_path) -> None:
    with pytest.raises(ReplayError, match=re.escape(f"{tmp_path / 'nowhere'}: no such run directory")):
        load_replay(tmp_path / "nowhere")
    expected = "not a run directory: no tlogs/vehicle_<I>.tlog and no timeseries.npz"
    with pytest.raises(ReplayError, match=re.escape(expected)):
        load_replay(tmp_path)
    write_tlog(tmp_path / "empty" / "tlogs" / "vehicle_1.tlog", [])
    with pytest.raises(ReplayError, match="no telemetry of any vehicle"):
        load_replay(tmp_path / "empty")


def test_heli_gcs_web_with_a_bad_replay_dir_says_so_and_exits_2(tmp_path) -> None:
    run = subprocess.run([sys.executable, "-m", "gcs_tools.cli.gcs", "web", "--replay", str(tmp_path / "missing"),
                          "--port", "0"], capture_output=True, text=True, timeout=60, cwd=ROOT)
    assert run.returncode == 2
    assert f"--replay {tmp_path / 'missing'}: no such run directory" in run.stderr


# -- the HTTP server ------------------------------------------------------------------------------------
class Served:
    """A WebView serving in a thread, and a client for it."""

    def __init__(self, source) -> None:
        self.view = WebView(source, 0)
        self.thread = threading.Thread(target=self.view.serve_forever, daemon=True)
        self.thread.start()

    def request(self, method: str, path: str, headers: dict | None = None) -> tuple[int, dict, dict]:
        conn = http.client.HTTPConnection("127.0.0.1", self.view.port, timeout=20)
        try:
            conn.request(method, path, headers=headers or {})
            response = conn.getresponse()
            body = response.read()
            kind = response.getheader("Content-Type", "")
            data = json.loads(body) if kind.startswith("application/json") and body else {"text": body.decode()}
            return response.status, data, dict(response.getheaders())
        finally:
            conn.close()

    def close(self) -> None:
        self.view.close()
        self.thread.join(5)


@pytest.fixture
def replay_server(tmp_path):
    served = Served(ReplaySource(load_replay(make_run(tmp_path / "run"))))
    yield served
    served.close()


def free_udp_port() -> int:
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


class FakeVehicle:
    """A follower on loopback: heartbeat and position at 5 Hz to the ground station's port, a
    COMMAND_ACK (ACCEPTED) for every COMMAND_LONG, a PARAM_VALUE for every PARAM_REQUEST_READ of a
    name in ``params``; it records the commands and the parameter reads it got."""

    def __init__(self, gcs_port: int, sysid: int = 7, params: dict[str, float] | None = None) -> None:
        self.sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self.sock.bind(("127.0.0.1", 0))
        self.sock.settimeout(0.05)
        self.mav = M.MAVLink(None, srcSystem=sysid, srcComponent=1)
        self.parser = M.MAVLink(None)
        self.gcs = ("127.0.0.1", gcs_port)
        self.commands: list[tuple[int, float, float]] = []
        self.params = dict(params or {})
        self.reads: list[str] = []
        self.stop = threading.Event()
        self.thread = threading.Thread(target=self._run, daemon=True)
        self.thread.start()

    def _run(self) -> None:
        next_beat, t = 0.0, 0.0
        while not self.stop.is_set():
            if time.monotonic() >= next_beat:
                next_beat = time.monotonic() + 0.2
                t += 0.2
                for msg in (heartbeat(Mode.TAKEOFF),
                            M.MAVLink_local_position_ned_message(round(t * 1000), 0, 0, -t, 0, 0, -1)):
                    self.sock.sendto(msg.pack(self.mav), self.gcs)
            try:
                data, address = self.sock.recvfrom(4096)
            except TimeoutError:
                continue
            for msg in self.parser.parse_buffer(data) or []:
                if msg.get_type() == "COMMAND_LONG":
                    self.commands.append((msg.command, msg.param2, msg.param3))
                    ack = M.MAVLink_command_ack_message(msg.command, M.MAV_RESULT_ACCEPTED, 0, 0, 255, 190)
                    self.sock.sendto(ack.pack(self.mav), address)
                elif msg.get_type() == "PARAM_REQUEST_READ":
                    self.reads.append(msg.param_id)
                    if msg.param_id in self.params:
                        self.send(param_value(msg.param_id, self.params[msg.param_id]), address)

    def send(self, msg, address=None) -> None:
        self.sock.sendto(msg.pack(self.mav), address or self.gcs)

    def close(self) -> None:
        self.stop.set()
        self.thread.join(2)
        self.sock.close()


@pytest.fixture
def live_server():
    port = free_udp_port()
    gs = GroundStation(listen=("127.0.0.1", port))
    served = Served(LiveSource(gs, f"udp 127.0.0.1:{port}"))
    yield served, port
    served.close()
    gs.close()


def test_the_page_and_its_three_assets_are_served_from_the_package(replay_server) -> None:
    status, page, headers = replay_server.request("GET", "/")
    assert status == 200 and headers["Content-Type"] == "text/html; charset=utf-8"
    assert '<script src="/static/app.js"></script>' in page["text"] and "http" not in page["text"].replace(
        "http-equiv", "")  # no CDN, nothing from elsewhere
    for path, kind in (("/static/app.js", "text/javascript"), ("/static/style.css", "text/css")):
        status, body, headers = replay_server.request("GET", path)
        assert status == 200 and headers["Content-Type"].startswith(kind) and len(body["text"]) > 1000
    status, body, _ = replay_server.request("GET", "/nothing")
    assert status == 404 and body["error"] == "/nothing: no such page"


def test_the_replay_api_gives_the_frame_at_a_link_time_and_refuses_a_bad_time(replay_server) -> None:
    status, info, _ = replay_server.request("GET", "/api/info")
    assert status == 200 and info["mode"] == "replay" and info["commands"] == []
    assert info["replay"]["t_start_s"] == 100.0 and info["replay"]["t_end_s"] == 112.0
    status, frame, _ = replay_server.request("GET", "/api/frame?t=103.5")
    assert status == 200 and frame["t_s"] == 103.5 and len(frame["vehicles"]) == 2
    assert frame["vehicles"][0]["position_ned_m"][0] == pytest.approx(3.5)
    status, frame, _ = replay_server.request("GET", "/api/frame?t=1e9")
    assert frame["t_s"] == 112.0  # clamped to the record
    for bad in ("abc", "nan"):
        status, body, _ = replay_server.request("GET", f"/api/frame?t={bad}")
        assert status == 400 and f"t='{bad}'" in body["error"]
    status, errors, _ = replay_server.request("GET", "/api/errors")
    assert status == 200 and len(errors["series"]["1"]) == 31


def test_nothing_but_a_confirmed_hold_or_land_is_accepted_and_a_replay_has_no_fleet_to_command(replay_server) -> None:
    for path in ("/api/command/arm", "/api/command/takeoff", "/api/command/mode", "/api/arm"):
        status, body, _ = replay_server.request("POST", path, {"X-Heliform-Confirm": path.rsplit("/", 1)[1]})
        assert status == 404 and "can only hold or land" in body["error"]
    status, body, headers = replay_server.request("GET", "/api/command/land")
    assert status == 405 and headers["Allow"] == "POST"
    for method in ("PUT", "DELETE", "PATCH", "OPTIONS"):
        assert replay_server.request(method, "/api/command/land")[0] == 405
    status, body, _ = replay_server.request("POST", "/api/command/land")
    assert status == 403 and "not confirmed" in body["error"]
    status, body, _ = replay_server.request("POST", "/api/command/land", {"X-Heliform-Confirm": "hold"})
    assert status == 403  # confirmed for another command
    status, body, _ = replay_server.request("POST", "/api/command/land",
                                            {"X-Heliform-Confirm": "land", "Origin": "http://evil.example"})
    assert status == 403 and "Origin" in body["error"]
    status, body, _ = replay_server.request("POST", "/api/command/land", {"X-Heliform-Confirm": "land"})
    assert status == 409 and "replay of a recorded run" in body["error"]


def read_events(port: int, seconds: float) -> list[tuple[str, dict]]:
    """The server-sent events of /api/stream for ``seconds``."""
    conn = http.client.HTTPConnection("127.0.0.1", port, timeout=5)
    conn.request("GET", "/api/stream")
    response = conn.getresponse()
    assert response.status == 200 and response.getheader("Content-Type") == "text/event-stream"
    events, kind, end = [], None, time.monotonic() + seconds
    while time.monotonic() < end:
        line = response.fp.readline().decode().rstrip("\n")
        if line.startswith("event: "):
            kind = line[7:]
        elif line.startswith("data: "):
            events.append((kind, json.loads(line[6:])))
    conn.close()
    return events


def test_with_no_fleet_the_live_stream_sends_10_frames_a_second_saying_no_vehicle_is_heard(live_server) -> None:
    served, port = live_server
    events = read_events(served.view.port, 2.0)
    assert events[0] == ("history", {"window_s": 60.0, "series": {}})
    frames = [data for kind, data in events if kind == "frame"]
    assert 17 <= len(frames) <= 22, len(frames)  # 10 Hz for 2 s
    assert all(f["heard"] is False and f["vehicles"] == [] for f in frames)
    assert frames[-1]["message"].startswith(f"No vehicle heard on udp 127.0.0.1:{port}")
    assert [f["seq"] for f in frames] == sorted(f["seq"] for f in frames)
    status, body, _ = served.request("POST", "/api/command/hold", {"X-Heliform-Confirm": "hold"})
    assert status == 503 and body["error"] == f"no vehicle heard on udp 127.0.0.1:{port}: nothing to hold"


def test_a_confirmed_hold_reaches_every_follower_heard_and_answers_with_their_acks(live_server) -> None:
    served, port = live_server
    vehicle = FakeVehicle(port, sysid=7)
    try:
        deadline = time.monotonic() + 5
        while time.monotonic() < deadline and not served.request("GET", "/api/frame")[1]["vehicles"]:
            time.sleep(0.1)
        frame = served.request("GET", "/api/frame")[1]
        assert [v["id"] for v in frame["vehicles"]] == [7] and frame["vehicles"][0]["mode"] == "TAKEOFF"
        assert frame["heard"] is True and frame["message"] is None
        status, body, _ = served.request("POST", "/api/command/arm", {"X-Heliform-Confirm": "arm"})
        assert status == 404
        status, body, _ = served.request("POST", "/api/command/hold", {"X-Heliform-Confirm": "hold"})
        assert status == 200, body
        assert body == {"command": "hold", "ok": True,
                        "answers": [{"id": 7, "accepted": True, "result": "ACCEPTED", "text": "vehicle 7: ACCEPTED"}]}
        status, body, _ = served.request("POST", "/api/command/land", {"X-Heliform-Confirm": "land"})
        assert status == 200 and body["ok"] is True
        assert vehicle.commands == [(M.MAV_CMD_DO_SET_MODE, 4.0, 3.0), (M.MAV_CMD_NAV_LAND, 0.0, 0.0)]  # AUTO.LOITER
    finally:
        vehicle.close()


def test_heli_gcs_web_refuses_a_rate_outside_1_to_20_and_a_port_that_is_taken(tmp_path) -> None:
    def web(*args: str) -> subprocess.CompletedProcess:
        return subprocess.run([sys.executable, "-m", "gcs_tools.cli.gcs", "web", *args], capture_output=True,
                              text=True, timeout=60, cwd=ROOT)

    run = web("--rate", "50", "--port", "0")
    assert run.returncode == 2 and "--rate 50: must be 1..20 frames per second" in run.stderr
    with socket.socket() as taken:
        taken.bind(("127.0.0.1", 0))
        taken.listen()
        port = taken.getsockname()[1]
        run = web("--replay", str(make_run(tmp_path / "run")), "--port", str(port))
    assert run.returncode == 2 and f"cannot serve on 127.0.0.1:{port}" in run.stderr


def test_the_live_view_reads_each_vehicle_s_fence_and_follows_a_gf_value_heard_later(live_server) -> None:
    served, port = live_server
    vehicle = FakeVehicle(port, sysid=7, params={"GF_ALT_MIN": 1.0, "GF_ALT_MAX": 120.0, "GF_MAX_HOR_DIST": 30.0,
                                                 "GF_MIN_SEP": 0.5, "GF_ACTION": 1.0})

    def fence() -> dict | None:
        vehicles = served.request("GET", "/api/frame")[1]["vehicles"]
        return vehicles[0]["fence"] if vehicles else None

    try:
        deadline = time.monotonic() + 5
        while time.monotonic() < deadline and not (fence() or {}).get("action"):
            time.sleep(0.1)
        assert fence() == {"alt_min_m": 1.0, "alt_max_m": 120.0, "max_hor_dist_m": 30.0, "min_sep_m": 0.5,
                           "action": "HOLD"}
        assert sorted(set(vehicle.reads)) == sorted(FENCE_PARAMS)  # by name, nothing else asked
        asked = len(vehicle.reads)
        vehicle.send(param_value("GF_MAX_HOR_DIST", 12.5))  # the answer to someone else's PARAM_SET, relayed
        deadline = time.monotonic() + 5
        while time.monotonic() < deadline and fence()["max_hor_dist_m"] != 12.5:
            time.sleep(0.1)
        assert fence()["max_hor_dist_m"] == 12.5
        time.sleep(2.5)  # longer than FENCE_ASK_S: a fence heard whole is not asked for again
        assert len(vehicle.reads) == asked
    finally:
        vehicle.close()


def test_a_vehicle_that_never_answers_for_its_fence_shows_it_unknown_and_is_asked_again(live_server) -> None:
    served, port = live_server
    vehicle = FakeVehicle(port, sysid=7)
    try:
        deadline = time.monotonic() + 8
        while time.monotonic() < deadline and vehicle.reads.count("GF_MAX_HOR_DIST") < 2:
            time.sleep(0.1)
        assert vehicle.reads.count("GF_MAX_HOR_DIST") >= 2  # every FENCE_ASK_S, 2 s
        frame = served.request("GET", "/api/frame")[1]
        assert frame["vehicles"][0]["fence"] is None and frame["vehicles"][0]["fence_status"] == "unknown"
    finally:
        vehicle.close()
