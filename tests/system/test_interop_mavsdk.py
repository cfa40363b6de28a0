"""MAVSDK (the 4.x native binding, unmodified) against an idle fleet of four: Part 13's executable target.

One fleet per module (``heli-fleet up --vehicles 4`` on shifted ports, :mod:`tests.support.interop_fleet`), one
:class:`mavsdk.Mavsdk` on its own GCS port discovering every node, and heliform's ground station watching on
another (positions, raw COMMAND_LONGs). Tests run in file order: on the ground first, then follower 1 flies
(arm, takeoff, hold, goto, RTL, land), then the leader's mission, then a separate fleet paced at 0.3x.

Each test marked ``xfail(strict=True)`` failed on the code before Part 13 for the reason it gives
(docs/interop.md has the table); the marker comes off when the implementation makes it pass.
"""

from __future__ import annotations

import math
import threading
import time

import pytest

mavsdk = pytest.importorskip("mavsdk", reason="MAVSDK not installed (pip install -e '.[test]': mavsdk>=3)")

from mavsdk import ComponentType, Configuration, Mavsdk  # noqa: E402
from mavsdk.plugins.action.action import Action  # noqa: E402
from mavsdk.plugins.info.info import Info, InfoError  # noqa: E402
from mavsdk.plugins.mission.mission import Mission, MissionItem, MissionPlan  # noqa: E402
from mavsdk.plugins.param.param import Param  # noqa: E402
from mavsdk.plugins.telemetry.telemetry import FlightMode, LandedState, Telemetry  # noqa: E402

from heliform.mavlink import heliform_dialect as mavlink  # noqa: E402
from tests.support.interop_fleet import FOLLOWERS, LEADER, PX4_HOLD, idle_fleet, px4_mode  # noqa: E402

M = mavlink
pytestmark = [pytest.mark.system, pytest.mark.interop]

#: What heliform's FORMATION shows as in MAVSDK once it is encoded as PX4 OFFBOARD (main 6; docs/interop.md).
FORMATION_AS = FlightMode.OFFBOARD
EARTH_R_M = 6_371_000.0


def _quiet(level, message, file, line) -> bool:
    return True  # MAVSDK logs every unanswered request at debug level: thousands of lines


class Client:
    """One MAVSDK instance and its plugins per discovered system, with the flight modes and landed states each
    system reported (recorded from MAVSDK's subscriptions, in order, without repeats)."""

    def __init__(self, port: int) -> None:
        mavsdk.log_subscribe(_quiet)
        self.mavsdk = Mavsdk(Configuration.create_with_component_type(ComponentType.GROUND_STATION))
        self.mavsdk.add_any_connection(f"udpin://127.0.0.1:{port}")
        self.systems: dict = {}
        self.plugins: dict = {}
        self.modes: dict[int, list[FlightMode]] = {}
        self.landed: dict[int, list[LandedState]] = {}
        self._lock = threading.Lock()

    def discover(self, wanted: set[int], timeout_s: float, settle_s: float) -> set[int]:
        """Wait until every system of ``wanted`` is known, then ``settle_s`` more; return every system id seen."""
        deadline = time.monotonic() + timeout_s
        while time.monotonic() < deadline and not wanted <= self._refresh():
            time.sleep(0.2)
        time.sleep(settle_s)
        return self._refresh()

    def _refresh(self) -> set[int]:
        for system in self.mavsdk.get_systems():
            sysid = system.get_system_id()
            if sysid not in self.systems:
                self.systems[sysid] = system
            else:
                system.destroy()
        return set(self.systems)

    def plugin(self, sysid: int, kind):
        key = (sysid, kind)
        if key not in self.plugins:
            self.plugins[key] = kind(self.systems[sysid])
        return self.plugins[key]

    def telemetry(self, sysid: int) -> Telemetry:
        return self.plugin(sysid, Telemetry)

    def action(self, sysid: int) -> Action:
        return self.plugin(sysid, Action)

    def record(self, sysid: int) -> None:
        """Subscribe to ``sysid``'s flight mode and landed state."""
        tel = self.telemetry(sysid)
        self.modes[sysid], self.landed[sysid] = [], []

        def keep(series: list, value) -> None:
            with self._lock:
                if not series or series[-1] != value:
                    series.append(value)

        tel.subscribe_flight_mode(lambda mode, _ud: keep(self.modes[sysid], mode))
        tel.subscribe_landed_state(lambda state, _ud: keep(self.landed[sysid], state))

    def modes_since(self, sysid: int, start: int) -> list[FlightMode]:
        with self._lock:
            return list(self.modes[sysid][start:])

    def landed_since(self, sysid: int, start: int) -> list[LandedState]:
        with self._lock:
            return list(self.landed[sysid][start:])

    def close(self) -> None:
        self.mavsdk.destroy()


@pytest.fixture(scope="module")
def fleet(tmp_path_factory):
    with idle_fleet(tmp_path_factory.mktemp("mavsdk"), n_clients=1) as running:
        client = Client(running.client_ports[0])
        running.seen = client.discover({*FOLLOWERS, LEADER}, 15.0, 2.0)
        for sysid in FOLLOWERS:
            client.record(sysid)
        running.client = client
        running.home_ned = {s: list(running.gs.vehicles[s].position_ned_m) for s in FOLLOWERS}
        try:
            yield running
        finally:
            client.close()


def wait(predicate, timeout_s: float, fleet=None, step_s: float = 0.2) -> bool:
    """Poll ``predicate`` (pumping the ground station when given) until it holds or ``timeout_s`` pass."""
    deadline = time.monotonic() + timeout_s
    while time.monotonic() < deadline:
        if predicate():
            return True
        fleet.gs.pump(step_s) if fleet is not None else time.sleep(step_s)
    return predicate()


def ned(fleet, sysid: int) -> list[float]:
    return list(fleet.gs.vehicles[sysid].position_ned_m)


def height(fleet, sysid: int) -> float:
    return -fleet.gs.vehicles[sysid].position_ned_m[2]


def fly(fleet, sysid: int, above_m: float = 1.5) -> None:
    """Arm and take off with MAVSDK (both work before Part 13) unless ``sysid`` is already airborne."""
    if height(fleet, sysid) > above_m and fleet.gs.vehicles[sysid].armed:
        return
    action = fleet.client.action(sysid)
    action.arm()
    action.takeoff()
    assert wait(lambda: height(fleet, sysid) > above_m, 20.0, fleet), f"{sysid} climbs above {above_m} m"


# ---------------------------------------------------------------- discovery, identity, health, on the ground

def test_discovery_finds_exactly_the_four_followers_and_the_leader_and_never_the_world(fleet) -> None:
    assert fleet.seen == {1, 2, 3, 4, 100}


def test_info_returns_a_version_and_a_stable_unique_uid_for_every_vehicle(fleet) -> None:
    def read(sysid: int):
        info = fleet.client.plugin(sysid, Info)
        deadline = time.monotonic() + 5.0
        while True:
            try:
                return info.get_version(), info.get_identification()
            except InfoError:
                if time.monotonic() > deadline:
                    raise
                time.sleep(0.25)

    uids = {}
    for sysid in (*FOLLOWERS, LEADER):
        version, ident = read(sysid)
        assert (version.flight_sw_major, version.flight_sw_minor, version.flight_sw_patch) != (0, 0, 0)
        assert ident.hardware_uid.strip("0") != "" or ident.legacy_uid != 0
        assert read(sysid)[1].hardware_uid == ident.hardware_uid  # stable
        uids[sysid] = (ident.hardware_uid, ident.legacy_uid)
    assert len(set(uids.values())) == 5  # unique


def test_health_is_ok_on_every_follower_within_10_s(fleet) -> None:
    def ok(sysid: int) -> bool:
        h = fleet.client.telemetry(sysid).health()
        return h.is_local_position_ok and h.is_global_position_ok and h.is_home_position_ok and h.is_armable

    assert wait(lambda: all(ok(s) for s in FOLLOWERS), 10.0)
    assert all(fleet.client.telemetry(s).health_all_ok() for s in FOLLOWERS)


def test_home_is_finite_and_within_1_m_of_each_follower_on_the_ground(fleet) -> None:
    for sysid in FOLLOWERS:
        tel = fleet.client.telemetry(sysid)
        assert wait(lambda tel=tel: math.isfinite(tel.home().latitude_deg), 5.0)
        home, here = tel.home(), tel.position()
        north = math.radians(home.latitude_deg - here.latitude_deg) * EARTH_R_M
        east = math.radians(home.longitude_deg - here.longitude_deg) * EARTH_R_M * math.cos(
            math.radians(here.latitude_deg))
        assert math.hypot(north, east) < 1.0
        assert abs(home.absolute_altitude_m - here.absolute_altitude_m) < 1.0


def test_landed_state_is_on_ground_for_every_follower_before_takeoff(fleet) -> None:
    assert wait(lambda: all(fleet.client.telemetry(s).landed_state() == LandedState.ON_GROUND for s in FOLLOWERS),
                3.0)


def test_flight_mode_of_an_idle_follower_reads_ready(fleet) -> None:
    assert wait(lambda: all(fleet.client.telemetry(s).flight_mode() == FlightMode.READY for s in FOLLOWERS), 3.0)


def test_available_modes_name_formation_and_the_current_mode_stream_reports_ready(fleet) -> None:
    heard: list = []

    def listen(msg) -> None:
        if msg.get_srcSystem() == 2 and msg.get_type() in ("AVAILABLE_MODES", "CURRENT_MODE"):
            heard.append(msg)

    fleet.gs.listeners.append(listen)
    try:
        (answer,) = fleet.gs.command([2], M.MAV_CMD_REQUEST_MESSAGE, M.MAVLINK_MSG_ID_AVAILABLE_MODES, 0)
        (one,) = fleet.gs.command([2], M.MAV_CMD_REQUEST_MESSAGE, M.MAVLINK_MSG_ID_AVAILABLE_MODES, 6)
        fleet.gs.pump(3.0)
    finally:
        fleet.gs.listeners.remove(listen)
    assert answer.accepted and one.accepted
    modes = [m for m in heard if m.get_type() == "AVAILABLE_MODES"]
    assert [m.mode_index for m in modes] == [1, 2, 3, 4, 5, 6, 7, 6]  # every mode, then index 6 alone
    assert {m.number_modes for m in modes} == {7}
    by_name = {m.mode_name: m for m in modes if m.mode_name}
    assert set(by_name) == {"FORMATION", "READY"}
    assert by_name["FORMATION"].custom_mode == 6 << 16 and by_name["FORMATION"].standard_mode == 0
    assert {m.standard_mode for m in modes} >= {M.MAV_STANDARD_MODE_POSITION_HOLD, M.MAV_STANDARD_MODE_SAFE_RECOVERY}
    current = [m for m in heard if m.get_type() == "CURRENT_MODE"]
    assert current and {m.custom_mode for m in current} == {4 << 16 | 1 << 24}  # AUTO.READY


def test_battery_is_unknown_or_plausible_never_zero_volts(fleet) -> None:
    battery = fleet.client.telemetry(1).battery()
    assert math.isnan(battery.voltage_v) or battery.voltage_v > 5.0


def test_a_connected_mavsdk_causes_no_warning_statustext_over_6_s(fleet) -> None:
    warnings: list[tuple[int, str]] = []

    def listen(msg) -> None:
        if msg.get_type() == "STATUSTEXT" and msg.severity <= M.MAV_SEVERITY_WARNING:
            warnings.append((msg.get_srcSystem(), msg.text))

    fleet.gs.listeners.append(listen)
    try:
        fleet.gs.pump(6.0)
    finally:
        fleet.gs.listeners.remove(listen)
    assert warnings == []


def test_the_leader_lists_its_parameters(fleet) -> None:
    params = fleet.client.plugin(LEADER, Param).get_all_params()
    assert len(params.int_params) + len(params.float_params) >= 1


# ---------------------------------------------------------------- follower 1 flies

def test_arm_through_mavsdk_is_accepted_and_the_follower_reports_armed(fleet) -> None:
    fleet.client.action(1).arm()
    assert wait(lambda: fleet.client.telemetry(1).armed(), 3.0)
    assert wait(lambda: fleet.gs.vehicles[1].armed, 2.0, fleet)


def test_takeoff_through_mavsdk_climbs_the_follower_above_1_m_within_15_s(fleet) -> None:
    fleet.modes_at_takeoff = len(fleet.client.modes[1])
    fleet.client.action(1).takeoff()
    assert wait(lambda: height(fleet, 1) > 1.0, 15.0, fleet)


def test_in_the_air_above_1_m_mavsdk_reads_in_air_and_landed_state_in_air(fleet) -> None:
    tel = fleet.client.telemetry(1)
    assert height(fleet, 1) > 1.0
    assert wait(tel.in_air, 3.0, fleet)  # TAKING_OFF counts as in the air
    # TAKING_OFF while AUTO.TAKEOFF climbs (as PX4 reports it), IN_AIR once the climb is over
    assert wait(lambda: tel.landed_state() == LandedState.IN_AIR, 15.0, fleet)
    assert LandedState.TAKING_OFF in fleet.client.landed[1] or LandedState.IN_AIR in fleet.client.landed[1]


def test_flight_mode_reads_takeoff_during_the_climb_then_hold(fleet) -> None:
    wait(lambda: abs(fleet.gs.vehicles[1].velocity_ned_mps[2]) < 0.05, 15.0, fleet)  # the climb is over
    seen = fleet.client.modes_since(1, fleet.modes_at_takeoff)
    assert FlightMode.TAKEOFF in seen
    assert wait(lambda: fleet.client.telemetry(1).flight_mode() == FlightMode.HOLD, 3.0, fleet)


def test_a_px4_mode_heliform_does_not_fly_is_refused(fleet) -> None:
    (answer,) = fleet.gs.action.command([1], M.MAV_CMD_DO_SET_MODE, M.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED, 5, 0)
    assert answer.result == M.MAV_RESULT_UNSUPPORTED and "ACRO" in answer.text


def test_hold_puts_the_follower_in_hold_and_mavsdk_reads_hold(fleet) -> None:
    fly(fleet, 1)
    fleet.client.action(1).hold()
    assert wait(lambda: px4_mode(fleet.gs.vehicles[1].heartbeat) == PX4_HOLD, 3.0, fleet)
    assert wait(lambda: fleet.client.telemetry(1).flight_mode() == FlightMode.HOLD, 3.0, fleet)


def test_qgc_route_set_mode_message_with_px4_hold_puts_the_follower_in_hold(fleet) -> None:
    fly(fleet, 1)
    fleet.client.action(1).land()  # leave HOLD first, so the change is observable
    fleet.gs.pump(1.0)
    fleet.gs.send(1, M.MAVLink_set_mode_message(1, M.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED, 4 << 16 | 3 << 24))
    assert wait(lambda: px4_mode(fleet.gs.vehicles[1].heartbeat) == PX4_HOLD, 3.0, fleet)


def test_qgc_route_pause_reposition_with_nan_position_is_accepted_and_holds(fleet) -> None:
    fly(fleet, 1)
    nan = float("nan")
    (answer,) = fleet.gs.action.command([1], M.MAV_CMD_DO_REPOSITION, -1.0, M.MAV_DO_REPOSITION_FLAGS_CHANGE_MODE,
                                        0.0, nan, nan, nan, nan)
    assert answer.accepted
    assert wait(lambda: px4_mode(fleet.gs.vehicles[1].heartbeat) == PX4_HOLD, 3.0, fleet)


def test_qgc_route_change_speed_to_2_m_s_is_accepted(fleet) -> None:
    nan = float("nan")
    (answer,) = fleet.gs.action.command([1], M.MAV_CMD_DO_CHANGE_SPEED, 1.0, 2.0, -1.0, 0.0, nan, nan, nan)
    assert answer.accepted


def test_goto_location_5_m_north_brings_the_follower_within_1_m_of_the_target(fleet) -> None:
    fly(fleet, 1)
    here = fleet.client.telemetry(1).position()
    start = ned(fleet, 1)
    lat = here.latitude_deg + math.degrees(5.0 / EARTH_R_M)
    fleet.client.action(1).goto_location(lat, here.longitude_deg, here.absolute_altitude_m, float("nan"))
    target = [start[0] + 5.0, start[1], start[2]]
    assert wait(lambda: math.dist(ned(fleet, 1), target) < 1.0, 20.0, fleet)


def test_return_to_launch_comes_home_lands_and_disarms(fleet) -> None:
    fly(fleet, 1)
    start, landed_from = len(fleet.client.modes[1]), len(fleet.client.landed[1])
    fleet.client.action(1).return_to_launch()
    assert wait(lambda: FlightMode.RETURN_TO_LAUNCH in fleet.client.modes_since(1, start), 3.0, fleet)
    home = fleet.home_ned[1]
    assert wait(lambda: not fleet.gs.vehicles[1].armed, 60.0, fleet)
    assert math.dist(ned(fleet, 1)[:2], home[:2]) < 1.0 and height(fleet, 1) < 0.3
    # EXTENDED_SYS_STATE comes at 1 Hz on MAVSDK's own link: ON_GROUND within a period of the disarm
    assert wait(lambda: fleet.client.telemetry(1).landed_state() == LandedState.ON_GROUND, 2.0, fleet)
    seen = fleet.client.landed_since(1, landed_from)  # IN_AIR first if RTL began in the takeoff
    # LANDING from the top of the descent over home, and never IN_AIR again
    assert LandedState.LANDING in seen and seen[seen.index(LandedState.LANDING):] == [LandedState.LANDING,
                                                                                       LandedState.ON_GROUND]


def test_land_through_mavsdk_brings_the_follower_down_within_40_s(fleet) -> None:
    fly(fleet, 1)
    fleet.modes_at_land = len(fleet.client.modes[1])
    fleet.client.action(1).land()
    assert wait(lambda: height(fleet, 1) < 0.2, 40.0, fleet)


def test_while_landing_mavsdk_reads_land_and_landing_then_on_ground(fleet) -> None:
    assert FlightMode.LAND in fleet.client.modes_since(1, fleet.modes_at_land)
    assert LandedState.LANDING in fleet.client.landed[1]
    assert wait(lambda: fleet.client.telemetry(1).landed_state() == LandedState.ON_GROUND, 10.0, fleet)


# ---------------------------------------------------------------- the leader's mission, flown by the formation

def _mission(fleet) -> MissionPlan:
    telemetry = fleet.client.telemetry(LEADER)  # a new plugin: its position is NaN until a GLOBAL_POSITION_INT
    assert wait(lambda: math.isfinite(telemetry.position().latitude_deg), 5.0, fleet)
    here = telemetry.position()
    d = math.degrees(20.0 / EARTH_R_M)
    e = d / math.cos(math.radians(here.latitude_deg))  # 20 m east (a degree of longitude is shorter)
    corners = [(d, 0.0), (d, e), (0.0, e)]
    return MissionPlan([MissionItem(here.latitude_deg + dn, here.longitude_deg + de, 10.0, 2.0, True)
                        for dn, de in corners])


def test_a_global_mission_uploaded_to_the_leader_downloads_equal(fleet) -> None:
    mission = fleet.client.plugin(LEADER, Mission)
    plan = _mission(fleet)
    mission.upload_mission(plan)
    fleet.mission_uploaded = plan
    back = mission.download_mission()
    assert len(back.mission_items) == len(plan.mission_items)
    for got, sent in zip(back.mission_items, plan.mission_items, strict=True):
        assert got.latitude_deg == pytest.approx(sent.latitude_deg, abs=1e-7)
        assert got.longitude_deg == pytest.approx(sent.longitude_deg, abs=1e-7)
        assert got.relative_altitude_m == pytest.approx(sent.relative_altitude_m, abs=0.01)


def test_the_formation_flies_the_leaders_mission_followers_tracking_within_3_m(fleet) -> None:
    plan = getattr(fleet, "mission_uploaded", None)
    assert plan is not None, "the upload above succeeded"
    for sysid in FOLLOWERS:
        fly(fleet, sysid)
    for sysid in FOLLOWERS:  # FORMATION as PX4 OFFBOARD (main 6, sub 0)
        (answer,) = fleet.gs.action.command([sysid], M.MAV_CMD_DO_SET_MODE, M.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED, 6, 0)
        assert answer.accepted
    assert wait(lambda: all(fleet.client.telemetry(s).flight_mode() == FORMATION_AS for s in FOLLOWERS), 5.0, fleet)
    mission = fleet.client.plugin(LEADER, Mission)
    mission.start_mission()
    start_leader = ned(fleet, LEADER)
    errors: list[float] = []

    def step() -> bool:
        errors.extend(float(fleet.gs.vehicles[s].formation.formation_error) for s in FOLLOWERS)
        return mission.is_mission_finished()

    assert wait(step, 90.0, fleet, step_s=0.5)
    assert math.dist(ned(fleet, LEADER)[:2], start_leader[:2]) > 15.0  # the leader went somewhere
    progress = mission.mission_progress()
    assert progress.current == progress.total == len(plan.mission_items)
    assert max(errors[-40:]) < 3.0


# ---------------------------------------------------------------- paced at 0.3x real time

def test_at_0_3x_real_time_mavsdk_never_reports_a_vehicle_disconnected_over_30_s(tmp_path) -> None:
    with idle_fleet(tmp_path, n_clients=1, speed=0.3) as slow:
        client = Client(slow.client_ports[0])
        try:
            assert client.discover({*FOLLOWERS, LEADER}, 20.0, 0.0) >= {*FOLLOWERS, LEADER}
            drops: list[int] = []
            for sysid in (*FOLLOWERS, LEADER):
                client.systems[sysid].subscribe_is_connected(
                    lambda connected, sid: None if connected else drops.append(sid), sysid)
            deadline = time.monotonic() + 30.0
            while time.monotonic() < deadline:
                slow.gs.pump(0.5)
            assert drops == []
            assert all(client.systems[s].is_connected() for s in (*FOLLOWERS, LEADER))
        finally:
            client.close()
