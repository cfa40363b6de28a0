"""heli-gcs web in a real browser: headless Chromium (Debian's ``/usr/bin/chromium``, driven by
Playwright) against an idle fleet of four started with ``heli-fleet up`` and commanded with
``heli-gcs`` subprocesses, then the replay of the run that fleet recorded.

Tests run in file order on one fleet: no fleet heard (a page of its own), take-off and the live
page, hold and land from the page's buttons, a flight controller killed, then the replay.
Screenshots go to pytest's temporary directory (their paths are printed) and, when
``HELIFORM_TEST_ARTIFACTS`` names a folder, are copied there.

One process owns the fleet's GCS port (14550 + K): the ``heli-gcs`` commands run before
``heli-gcs web`` takes the port (``docs/web.md``). Take-off is slowed to 0.5 m/s
(``param set TKO_SPEED``) so the climb outlasts the start of the page. The fence is set to 12 m
around home, 10 m for vehicle 1 (``param set GF_MAX_HOR_DIST``; the four take off 6 m or less from
home), so the page has two to draw inside the map's window.
"""

from __future__ import annotations

import contextlib
import json
import os
import random
import shutil
import signal
import socket
import subprocess
import sys
import time
import urllib.request
from pathlib import Path

import pytest

from tests.support import ROOT, reaped

CHROMIUM = Path("/usr/bin/chromium")
pytestmark = pytest.mark.skipif(
    not CHROMIUM.exists() and not os.environ.get("CI"),
    reason="Debian's chromium is not installed (apt-get install chromium); under CI it must be")
CHROMIUM_ARGS = ["--headless", "--no-sandbox", "--disable-gpu", "--disable-quic", "--no-first-run",
                 "--disable-background-networking", "--disable-component-update", "--disable-sync"]
FOLLOWERS = ["1", "2", "3", "4"]


def heli_gcs(port: int, *args: str, timeout: float = 60.0) -> subprocess.CompletedProcess:
    command = [sys.executable, "-m", "gcs_tools.cli.gcs", "--listen", f"127.0.0.1:{port}", *args]
    return subprocess.run(command, capture_output=True, text=True, timeout=timeout, cwd=ROOT)


@contextlib.contextmanager
def web_server(*args: str):
    """``heli-gcs ARGS web --port 0 ...`` as a subprocess; yields (process, url) once it serves."""
    process = subprocess.Popen([sys.executable, "-m", "gcs_tools.cli.gcs", *args, "--port", "0"], cwd=ROOT,
                               stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True)
    with reaped(process):
        line = process.stdout.readline()  # it prints this one line, then serves
        assert "serving http://127.0.0.1:" in line, line + process.stdout.read()
        url = line.split("serving ", 1)[1].split(" ", 1)[0]
        yield process, url
        process.terminate()  # SIGTERM: a clean stop
        assert process.wait(10) == 0


def fleet_pids(run_dir: Path) -> dict[str, int]:
    """The fleet's processes (found by their fleet file), by name: ``fcs1``.., ``leader``, ``world``..."""
    fleet_file = str(run_dir / "fleet.toml")
    found = {}
    for entry in Path("/proc").iterdir():
        if not entry.name.isdigit():
            continue
        try:
            args = (entry / "cmdline").read_bytes().decode(errors="replace").split("\0")
        except OSError:
            continue
        if fleet_file not in args:
            continue
        if "fcs.cli" in args:
            found["leader" if "--leader" in args else f"fcs{args[args.index('--id') + 1]}"] = int(entry.name)
        else:
            found[args[2] if len(args) > 2 else entry.name] = int(entry.name)
    return found


def screenshot(page, name: str, folder: Path) -> Path:
    path = folder / f"{name}.png"
    page.screenshot(path=str(path), full_page=True)
    target = os.environ.get("HELIFORM_TEST_ARTIFACTS")
    if target:
        Path(target).mkdir(parents=True, exist_ok=True)
        shutil.copyfile(path, Path(target) / path.name)
    print(f"screenshot: {path}")
    return path


def markers(page) -> dict[str, dict]:
    """The vehicles drawn on the map: id -> north, east, alt (m), mode, lost."""
    rows = page.eval_on_selector_all(
        "#map g.vehicle", "els => els.map(e => [e.dataset.id, +e.dataset.north, +e.dataset.east, +e.dataset.alt,"
                          " e.dataset.mode, e.dataset.lost === 'true'])")
    return {r[0]: {"north": r[1], "east": r[2], "alt": r[3], "mode": r[4], "lost": r[5]} for r in rows}


def wait_until(predicate, timeout_s: float, what: str, poll_s: float = 0.1):
    end = time.monotonic() + timeout_s
    while time.monotonic() < end:
        value = predicate()
        if value:
            return value
        time.sleep(poll_s)
    raise AssertionError(f"not within {timeout_s} s: {what}")


@pytest.fixture(scope="module")
def browser(tmp_path_factory):
    from playwright.sync_api import sync_playwright

    with sync_playwright() as playwright:
        context = playwright.chromium.launch_persistent_context(
            str(tmp_path_factory.mktemp("chromium-profile")), executable_path=str(CHROMIUM), headless=True,
            args=CHROMIUM_ARGS, viewport={"width": 1400, "height": 1000})
        yield context
        context.close()


@pytest.fixture(scope="module")
def shots(tmp_path_factory) -> Path:
    return tmp_path_factory.mktemp("screenshots")


def standby(gs) -> bool:
    """Every follower heard saying STANDBY (plant link up: arming is accepted)."""
    from heliform.mavlink import heliform_dialect as mavlink

    return all(s in gs.vehicles and gs.vehicles[s].heartbeat is not None
               and gs.vehicles[s].heartbeat.system_status == mavlink.MAV_STATE_STANDBY for s in (1, 2, 3, 4))


def start_idle_fleet(run: Path, log_path: Path, tries: int = 3) -> tuple[subprocess.Popen, int]:
    """``heli-fleet up --vehicles 4`` with a random port offset; another offset when a port is
    taken (the machine is shared). Returns the launcher, once every follower says STANDBY, and
    the fleet's GCS port."""
    from gcs_tools.station.ground_station import GroundStation

    for attempt in range(tries):
        offset = random.randrange(3300, 3360)  # every port of the fleet below 18000
        gcs_port = 14550 + offset
        with open(log_path, "w") as log:
            command = [sys.executable, "-m", "gcs_tools.cli.fleet", "up", "--vehicles", "4", "--out", str(run),
                       "--port-offset", str(offset)]
            launcher = subprocess.Popen(command, cwd=ROOT, stdout=log, stderr=subprocess.STDOUT)
        try:
            gs = GroundStation(listen=("127.0.0.1", gcs_port))
        except OSError:
            gs = None
        try:
            deadline = time.monotonic() + 150
            while gs is not None and time.monotonic() < deadline and not standby(gs) and launcher.poll() is None:
                gs.pump(0.2)
            if gs is not None and standby(gs):
                return launcher, gcs_port
        finally:
            if gs is not None:
                gs.close()  # the port is heli-gcs's from here on
        launcher.send_signal(signal.SIGINT)
        with contextlib.suppress(subprocess.TimeoutExpired):
            launcher.wait(30)
        if launcher.poll() is None:
            launcher.kill()
            launcher.wait()
        if "Address already in use" not in "".join(p.read_text(errors="replace") for p in (run / "logs").glob("*")):
            break
        print(f"fleet ports of offset {offset} taken (attempt {attempt + 1}); another offset")
    raise AssertionError(f"the fleet did not come up; see {log_path} and {run / 'logs'}")


@pytest.fixture(scope="module")
def fleet(tmp_path_factory):
    """An idle fleet of four (``heli-fleet up --vehicles 4``), every follower in STANDBY."""
    run = tmp_path_factory.mktemp("web-fleet") / "run"
    launcher = None
    try:
        launcher, gcs_port = start_idle_fleet(run, run.parent / "heli-fleet-up.log")
        with reaped(launcher):
            yield {"run": run, "gcs_port": gcs_port, "launcher": launcher}
            if launcher.poll() is None:
                launcher.send_signal(signal.SIGCONT)  # should a test have left it paused
                launcher.send_signal(signal.SIGINT)
            with contextlib.suppress(subprocess.TimeoutExpired):
                launcher.wait(60)
    finally:
        for pid in fleet_pids(run).values():  # nothing of the fleet outlives the module
            with contextlib.suppress(ProcessLookupError):
                os.kill(pid, signal.SIGKILL)


@pytest.fixture(scope="module")
def live_page(fleet, browser):
    """Take-off through heli-gcs, then heli-gcs web on the fleet's GCS port, open in the browser."""
    port = fleet["gcs_port"]
    for args in (("param", "set", "TKO_SPEED", "0.5", "--all"), ("param", "set", "GF_MAX_HOR_DIST", "12", "--all"),
                 ("param", "set", "GF_MAX_HOR_DIST", "10", "--id", "1"), ("arm", "--all"),
                 ("takeoff", "--all", "--alt", "5")):
        run = heli_gcs(port, *args)
        assert run.returncode == 0, run.stdout + run.stderr
        assert run.stdout.count("ACCEPTED") == (1 if "--id" in args else 4), run.stdout
    took_off = time.monotonic()
    with web_server("--listen", f"127.0.0.1:{port}", "web") as (process, url):
        page = browser.new_page()
        errors: list[str] = []
        page.on("pageerror", lambda exc: errors.append(str(exc)))
        page.goto(url)
        yield {"page": page, "url": url, "took_off": took_off, "errors": errors, "web": process}
        page.close()


def test_with_no_fleet_the_page_says_no_vehicle_is_heard_on_the_address_it_listens_on(browser, shots) -> None:
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
        s.bind(("127.0.0.1", 0))
        port = s.getsockname()[1]
    with web_server("--listen", f"127.0.0.1:{port}", "web") as (_, url):
        page = browser.new_page()
        page.goto(url)
        banner = page.locator("#banner")
        banner.wait_for(state="visible", timeout=10_000)
        assert banner.inner_text().startswith(f"No vehicle heard on udp 127.0.0.1:{port}")
        assert markers(page) == {}
        assert page.locator("#vehicles tbody").inner_text().strip() == "no vehicle heard"
        assert page.locator("#commands").is_visible()  # live: the buttons are there, with nobody to command
        screenshot(page, "web-no-fleet", shots)
        page.close()


def test_after_arming_and_taking_off_through_heli_gcs_the_page_shows_4_vehicles_whose_positions_change(
        live_page, shots) -> None:
    page = live_page["page"]
    first = wait_until(lambda: (m := markers(page)) and len(m) == 4 and m, 15.0, "4 vehicles on the map")
    shown = time.monotonic()
    print(f"page showing the fleet {shown - live_page['took_off']:.1f} s after the take-off command")
    assert sorted(first) == FOLLOWERS
    for sysid in FOLLOWERS:
        assert not first[sysid]["lost"] and first[sysid]["mode"] == "TAKEOFF"
        assert first[sysid]["east"] == pytest.approx(4.0 * (int(sysid) - 2.5), abs=0.2)  # line abreast, 4 m apart

    def climbed() -> dict | None:
        # Each marker 0.1 m higher than it was: climbing (0.5 m/s peak; on the ground it moves < 1 mm). The
        # take-off reference starts smoothly and the idle fleet's clock is paced at real time only as far as
        # the machine keeps up, so the test waits for the climb rather than for a wall-clock second.
        now = markers(page)
        return now if sorted(now) == FOLLOWERS and all(
            now[s]["alt"] - first[s]["alt"] > 0.1 for s in FOLLOWERS) else None

    second = wait_until(climbed, 10.0, "every vehicle 0.1 m higher on the page")
    print(f"every marker 0.1 m higher {time.monotonic() - shown:.1f} s later")
    for sysid in FOLLOWERS:
        assert second[sysid]["east"] == pytest.approx(first[sysid]["east"], abs=0.1)  # straight up
    assert page.locator("#banner").is_hidden()
    assert page.locator("#vehicles tbody tr").count() == 5  # four followers and the leader
    assert live_page["errors"] == []
    screenshot(page, "web-live-takeoff", shots)


def fence_circles(page) -> dict[str, dict]:
    """The fence circles on the map: ids (comma-separated) -> radius (m, and px) and centre (px)."""
    rows = page.eval_on_selector_all(
        "#map circle.fence", "els => els.map(e => [e.dataset.ids, +e.dataset.radiusM, +e.getAttribute('r'),"
                             " +e.getAttribute('cx'), +e.getAttribute('cy')])")
    return {r[0]: {"radius_m": r[1], "r_px": r[2], "cx": r[3], "cy": r[4]} for r in rows}


def test_the_page_draws_each_vehicle_s_fence_around_home_at_the_map_s_scale_with_its_limits_in_text(
        live_page, shots) -> None:
    page = live_page["page"]
    circles = wait_until(lambda: (c := fence_circles(page)) and len(c) == 3 and c, 10.0,
                         "the fences of vehicle 1, of 2-4 and of the leader on the map")
    assert {ids: c["radius_m"] for ids, c in circles.items()} == {"1": 10.0, "2,3,4": 12.0, "100": 1000.0}
    ext = page.evaluate("window.heliformView.extent")
    k = 600 / ext["span"]  # px per metre: the map is 600 px wide
    home = ((0 - ext["ce"]) * k + 300, (ext["cn"] - 0) * k + 300)
    for c in circles.values():
        assert c["r_px"] == pytest.approx(c["radius_m"] * k, abs=0.01)
        assert (c["cx"], c["cy"]) == (pytest.approx(home[0], abs=0.1), pytest.approx(home[1], abs=0.1))
    print(f"map span {ext['span']} m: the 10 m fence is a circle of {circles['1']['r_px']:.1f} px")
    text = page.locator("#fence").inner_text()
    assert "vehicle 1: 10 m from home · floor 1 m · ceiling 120 m · separation 0.5 m · on breach HOLD" in text
    assert "vehicles 2, 3, 4: 12 m from home · floor 1 m · ceiling 120 m · separation 0.5 m · on breach HOLD" in text
    assert "vehicle L100: 1000 m from home · floor 1 m · ceiling 120 m" in text
    assert {m["lost"] for m in markers(page).values()} == {False}
    fence_cells = page.eval_on_selector_all("#vehicles tbody tr td:last-child", "els => els.map(e => e.textContent)")
    assert fence_cells == ["in"] * 5  # four followers, in TAKEOFF or HOLD near home, and the leader
    assert page.locator("#altitude line.fence-floor").get_attribute("data-alt-m") == "1"
    screenshot(page, "web-live-fence", shots)


def test_the_page_updates_between_5_and_10_times_a_second_without_reloading(live_page) -> None:
    page = live_page["page"]
    start, t0 = page.evaluate("[window.heliformView.frames, performance.now()]")
    time.sleep(2.0)
    end, t1 = page.evaluate("[window.heliformView.frames, performance.now()]")
    counted = (end - start) / ((t1 - t0) / 1000)
    rate = page.evaluate("window.heliformView.rateHz")
    print(f"{end - start} frames in {(t1 - t0) / 1000:.2f} s: {counted:.2f} Hz; the page's own figure: {rate:.2f} Hz")
    assert 5.0 <= rate <= 11.0  # 10 Hz nominal; a late frame is followed by an early one
    assert 5.0 <= counted <= 11.0
    assert page.locator("#rate").inner_text().endswith("frames/s")


def answered(page, command: str) -> bool:
    """The page shows the answers to ``command`` (every vehicle's line)."""
    text = page.locator("#command-result").inner_text()
    return text.startswith(f"{command}: ") and "vehicle 4" in text


def test_hold_all_asks_first_then_every_vehicle_holds_and_the_page_shows_their_acks(live_page, shots) -> None:
    page = live_page["page"]
    wait_until(lambda: all(m["alt"] > 2.0 for m in markers(page).values()), 30.0, "every vehicle above 2 m")
    page.click("#hold-button")
    assert page.locator("#confirm").is_visible()
    assert "HOLD" in page.locator("#confirm-text").inner_text()
    page.click("#confirm-cancel")
    # the dialog's close event (which writes the result) comes as a task after the click
    wait_until(lambda: page.locator("#command-result").inner_text() == "hold: cancelled, nothing sent", 5.0,
               "the cancellation shown")
    assert {m["mode"] for m in markers(page).values()} == {"TAKEOFF"}
    page.click("#hold-button")
    page.click("#confirm-ok")
    wait_until(lambda: answered(page, "hold"), 10.0, "the answers shown")
    result = page.locator("#command-result").inner_text()
    assert result.splitlines() == ["hold: accepted by all", *(f"vehicle {i}: ACCEPTED" for i in FOLLOWERS)]
    wait_until(lambda: {m["mode"] for m in markers(page).values()} == {"HOLD"}, 5.0, "every vehicle in HOLD")
    screenshot(page, "web-live-hold", shots)


def test_land_all_lands_every_vehicle(live_page) -> None:
    page = live_page["page"]
    page.click("#land-button")
    assert "Land every follower heard (4)" in page.locator("#confirm-text").inner_text()
    page.click("#confirm-ok")
    wait_until(lambda: answered(page, "land"), 10.0, "the answers shown")
    assert page.locator("#command-result").inner_text().startswith("land: accepted by all")
    wait_until(lambda: {m["mode"] for m in markers(page).values()} == {"LAND"}, 5.0, "every vehicle in LAND")


def test_a_flight_controller_killed_mid_run_shows_as_lost_while_the_others_are_still_heard(
        live_page, fleet, shots) -> None:
    """The launcher is paused meanwhile (SIGSTOP): left alone, it stops the whole fleet as soon as
    one process dies, and the others would go silent a fraction of a second after the killed one."""
    page = live_page["page"]
    pids = fleet_pids(fleet["run"])
    assert {"fcs1", "fcs2", "fcs3", "fcs4", "leader"} <= set(pids), pids
    launcher = fleet["launcher"]
    os.kill(launcher.pid, signal.SIGSTOP)
    try:
        os.kill(pids["fcs4"], signal.SIGKILL)
        killed = time.monotonic()
        shown = wait_until(lambda: (m := markers(page)) and m["4"]["lost"] and m, 10.0, "vehicle 4 LOST")
        print(f"vehicle 4 shown LOST {time.monotonic() - killed:.1f} s after its heli-fcs was killed")
        assert [shown[i]["lost"] for i in FOLLOWERS] == [False, False, False, True]
        row = page.locator('#vehicles tbody tr[data-id="4"]')
        assert row.get_attribute("class") == "lost" and row.locator("td.link").inner_text().startswith("LOST")
        assert page.eval_on_selector('#map g.vehicle[data-id="4"] text', "e => e.textContent") == "4 LOST"
        assert page.locator("#counts").inner_text().endswith("1 lost")
        screenshot(page, "web-live-vehicle-lost", shots)
        time.sleep(max(0.0, killed + 6.0 - time.monotonic()))  # twice the silence that makes a vehicle LOST
        assert [markers(page)[i]["lost"] for i in FOLLOWERS] == [False, False, False, True]
        assert page.locator("#banner").is_hidden()
    finally:
        os.kill(launcher.pid, signal.SIGCONT)  # it sees fcs4 dead and stops the fleet


def frame_at(url: str, t: float) -> dict:
    with urllib.request.urlopen(f"{url}api/frame?t={t}", timeout=10) as response:
        return json.loads(response.read())


def test_the_replay_of_the_recorded_run_moves_the_vehicles_with_its_slider(fleet, browser, shots) -> None:
    fleet["launcher"].wait(60)  # the kill ended the fleet: its run record is complete
    with web_server("web", "--replay", str(fleet["run"])) as (_, url):
        with urllib.request.urlopen(f"{url}api/info", timeout=10) as response:
            replay = json.loads(response.read())["replay"]
        assert replay["kind"] == "tlog" and replay["vehicles"] == [1, 2, 3, 4]
        times = [replay["t_start_s"] + 0.5 * k for k in range(int((replay["t_end_s"] - replay["t_start_s"]) / 0.5))]
        altitudes = {t: [-v["position_ned_m"][2] for v in frame_at(url, t)["vehicles"]] for t in times}
        on_ground = next(t for t, alts in altitudes.items() if len(alts) == 4 and max(alts) < 0.05)
        highest = max(times, key=lambda t: min(altitudes[t], default=0.0))
        assert min(altitudes[highest]) > 2.0, altitudes[highest]

        page = browser.new_page()
        page.goto(url)
        page.locator("#replay-bar").wait_for(state="visible", timeout=10_000)
        assert page.locator("#commands").is_hidden()  # nothing to command in a replay

        def show(t: float) -> dict:
            page.fill("#time-slider", str(t))
            wait_until(lambda: abs(page.evaluate("window.heliformView.last.t_s") - t) < 0.11, 5.0, f"frame at {t}")
            return markers(page)

        ground, high = show(on_ground), show(highest)
        # the recorder heard no PARAM_VALUE (heli-gcs's reads and writes were answered to heli-gcs): no fence assumed
        assert fence_circles(page) == {}
        assert "vehicles 1, 2, 3, 4, L100: unknown (no GF_* parameter heard)" in page.locator("#fence").inner_text()
        assert sorted(ground) == sorted(high) == FOLLOWERS
        for sysid in FOLLOWERS:
            assert ground[sysid]["alt"] < 0.05 and high[sysid]["alt"] > 2.0
            assert high[sysid]["alt"] - ground[sysid]["alt"] > 2.0
        screenshot(page, "web-replay", shots)

        show(on_ground)
        page.click("#play-button")
        time.sleep(1.5)
        page.click("#play-button")  # pause
        paused = page.evaluate("window.heliformView.replay.t")
        assert paused - on_ground == pytest.approx(1.5, abs=0.5)  # 1x: link s per wall s
        time.sleep(0.5)
        assert page.evaluate("window.heliformView.replay.t") == paused
        page.close()
