"""Zenoh deployment security (docs/security.md): authentication, per-key access control, TLS.

Real router processes (``python -m gcs_tools.fleet.router --fleet``) with the generated files; the
genuine vehicles are :class:`NeighbourLink` s, the rogue a raw session holding vehicle 5's
credentials. Zenoh ports 30100-30400.
"""

from __future__ import annotations

import json
import stat
import subprocess
import sys
import time
from collections.abc import Iterator
from contextlib import contextmanager
from pathlib import Path

import numpy as np
import pytest
import zenoh

from fcs.neighbours import LinkCounters, NeighbourLink, zenoh_config
from fcs.state_codec import encode_vehicle
from gcs_tools.fleet.launcher import write_fleet_file
from gcs_tools.fleet.router import AclAudit
from gcs_tools.fleet.secure import secure_fleet
from gcs_tools.fleet.up import idle_scenario
from heliform.config import ConfigError
from heliform.fleet import Fleet, load_fleet
from heliform.zenoh_security import SessionSecurity, read_credential
from tests.support import ROOT, reaped

PREFIX = "heliform/sec"


def make_fleet(directory: Path, port: int, tls: bool = False, acl: bool = True, n: int = 5) -> Path:
    """A fleet of ``n`` followers at ``tcp/`` (or ``tls/``) 127.0.0.1:``port`` with a security folder."""
    scenario = idle_scenario(directory / f"idle{n}.toml", n)
    path = write_fleet_file(directory / "fleet.toml", str(scenario), name="sec", zenoh_port=port)
    secure_fleet(path, directory / "zenoh-secure", tls=tls, acl=acl, apply=True)
    return path


@contextmanager
def router_process(fleet_path: Path) -> Iterator[dict]:
    """A router process for ``fleet_path``; yields a dict that gets ``"out"`` (its whole stdout)
    once the block ends and the router has stopped on SIGTERM."""
    process = subprocess.Popen([sys.executable, "-m", "gcs_tools.fleet.router", "--fleet", str(fleet_path)],
                               stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, cwd=ROOT)
    result: dict = {}
    with reaped(process):
        ready = process.stdout.readline()
        assert ready.startswith("ready: zenoh router "), ready + process.stderr.read()
        result["ready"] = ready
        try:
            yield result
        finally:
            process.terminate()
            out, err = process.communicate(timeout=20)
            result.update(out=ready + out, err=err, code=process.returncode)


def rogue_session(fleet: Fleet, user: str = "vehicle5", **changes) -> zenoh.Session:
    """A raw client session with ``user``'s genuine credentials (``changes`` override its settings)."""
    security = fleet.zenoh_security.node_session(user)
    fields = {f: getattr(security, f) for f in ("user", "password", "root_ca")}
    fields.update(changes)
    return zenoh.open(zenoh_config("client", connect=fleet.zenoh_connect, security=SessionSecurity(**fields)))


def genuine(k: int) -> np.ndarray:
    return np.arange(9, dtype=float) + 10.0 * k


def fly_rogue_attempt(fleet: Fleet) -> tuple[LinkCounters, list[np.ndarray], list[int]]:
    """Vehicle 2 publishes 5 states (t = 0..4 ticks), a rogue with vehicle 5's credentials puts 4
    forged vehicle-2 payloads (sender 2, t = 0..3 and 10..11 ticks), declares liveliness token
    ``alive/7``, then puts a marker on its own key (after which the router has handled all its
    earlier messages). Returns vehicle 3's counters, the states it holds for vehicle 2 (by time)
    and the processes whose liveliness it saw."""
    with NeighbourLink(2, fleet) as two, NeighbourLink(3, fleet) as three:
        three.subscribe([2, 5])
        two.subscribe([])
        assert two.wait_alive([3], 10.0) and three.wait_alive([2], 10.0)
        rogue = rogue_session(fleet)
        try:
            token = rogue.liveliness().declare_token(f"{PREFIX}/alive/7")
            for k, t in enumerate((0, 1, 10, 11)):
                rogue.put(f"{PREFIX}/vehicle/2/state", encode_vehicle(2, 1000 + k, 5000 * t, np.full(9, -99.0)))
            for k in range(5):
                two.publish(5000 * k, genuine(k))
            rogue.put(f"{PREFIX}/vehicle/5/state", encode_vehicle(5, 0, 5000 * 11, np.zeros(9)))
            deadline = time.monotonic() + 10.0
            while not (three.has(5, 5000 * 11) and all(three.has(2, 5000 * k) for k in range(5))):
                assert time.monotonic() < deadline, f"vehicle 3 missing samples: {three.counters()}"
                time.sleep(0.01)
            time.sleep(0.2)  # anything else in flight from vehicle 2 lands too
            held = [three.sample(2, 5000 * t).fields.copy() for t in (0, 1, 2, 3, 4, 10, 11) if three.has(2, 5000 * t)]
            alive = sorted(three.liveliness())
            counters = three.counters()
            token.undeclare()
        finally:
            rogue.close()
    return counters, held, alive


def test_with_access_control_a_rogue_on_vehicle_2s_key_changes_nothing_vehicle_3_flies_and_the_router_counts_it(
        tmp_path: Path) -> None:
    fleet = load_fleet(make_fleet(tmp_path, 30110))
    with router_process(tmp_path / "fleet.toml") as router:
        counters, held, alive = fly_rogue_attempt(fleet)
    assert counters.received == 5 + 1  # vehicle 2's five genuine states and the rogue's own marker
    assert counters.rejected_total == 0 and counters.duplicates == 0
    assert len(held) == 5
    for k, fields in enumerate(held):
        np.testing.assert_array_equal(fields, genuine(k))
    assert alive == [2]  # the rogue's token alive/7 never reached vehicle 3
    out = router["out"]
    assert router["code"] == 0
    denied = [line for line in out.splitlines() if line.startswith("router: denied put (ingress) on "
                                                                   f"{PREFIX}/vehicle/2/state by vehicle5")]
    assert len(denied) == 4, out
    assert [line.rsplit(", ", 1)[1] for line in denied] == ["1 so far", "2 so far", "3 so far", "4 so far"]
    assert f"router: denied liveliness_token (ingress) on {PREFIX}/alive/7 by vehicle5" in out
    assert (f"router: access control denied 5 messages: 4 put on {PREFIX}/vehicle/2/state by vehicle5; "
            f"1 liveliness_token on {PREFIX}/alive/7 by vehicle5") in out
    users = sorted(line.split(" is ")[1].split(" (")[0] for line in out.splitlines()
                   if line.startswith("router: session "))
    assert users == ["vehicle2", "vehicle3", "vehicle5"]


def test_without_access_control_the_same_rogue_is_accepted_which_is_what_the_acl_stops(tmp_path: Path) -> None:
    fleet = load_fleet(make_fleet(tmp_path, 30120, acl=False))
    with router_process(tmp_path / "fleet.toml") as router:
        counters, held, alive = fly_rogue_attempt(fleet)
    assert "access control" not in router["ready"]
    # the forged t = 10 and 11 samples are buffered (t = 0 and 1 too when they beat the genuine ones):
    # vehicle 3 would fly on them
    forged = sum(bool(np.all(fields == -99.0)) for fields in held)
    assert 2 <= forged <= 4 and len(held) == 7
    assert counters.rejected_total == 0  # a valid payload with the right sender id passes the codec
    assert 7 in alive


def test_anonymous_wrong_password_and_unknown_user_sessions_are_refused_at_connect(tmp_path: Path) -> None:
    fleet = load_fleet(make_fleet(tmp_path, 30130))
    with router_process(tmp_path / "fleet.toml"):
        for security in (None, SessionSecurity(user="vehicle2", password="not-the-password"),
                         SessionSecurity(user="vehicle9", password="whatever")):
            with pytest.raises(zenoh.ZError, match="Unable to connect"):
                zenoh.open(zenoh_config("client", connect=fleet.zenoh_connect, security=security))
        rogue_session(fleet, "vehicle2").close()  # the genuine password of the same user connects


def test_over_tls_only_a_client_with_the_fleet_ca_connects_and_exchanges_states(tmp_path: Path) -> None:
    fleet = load_fleet(make_fleet(tmp_path / "a", 30140, tls=True))
    other_ca = load_fleet(make_fleet(tmp_path / "b", 30141, tls=True)).zenoh_security.ca_file
    assert fleet.zenoh_connect == ("tls/127.0.0.1:30140",)
    with router_process(tmp_path / "a" / "fleet.toml") as router:
        assert "(authentication, tls, access control, audit)" in router["ready"]
        for changes in ({"root_ca": None}, {"root_ca": other_ca}):
            with pytest.raises(zenoh.ZError, match="Unable to connect"):
                rogue_session(fleet, "vehicle2", **changes)
        plain = fleet.zenoh_security.node_session("vehicle2")
        with pytest.raises(zenoh.ZError, match="Unable to connect"):
            zenoh.open(zenoh_config("client", connect=["tcp/127.0.0.1:30140"], security=plain))
        with NeighbourLink(2, fleet) as two, NeighbourLink(3, fleet) as three:
            three.subscribe([2])
            two.subscribe([])
            assert two.wait_alive([3], 10.0)
            for k in range(3):
                two.publish(5000 * k, genuine(k))
            assert all(three.wait_for(5000 * k, 10.0) for k in range(3))
            np.testing.assert_array_equal(three.neighbour_array([2], 5000 * 2), [genuine(2)])
    assert "router: session " in router["out"] and "is vehicle3 (tls, lo)" in router["out"]


def write_secure_text(tmp_path: Path, section: str, endpoint: str = "tcp/127.0.0.1:30150") -> Path:
    scenario = idle_scenario(tmp_path / "idle2.toml", 2)
    path = write_fleet_file(tmp_path / "fleet.toml", str(scenario), name="sec", zenoh_port=30150)
    text = path.read_text().replace('"tcp/127.0.0.1:30150"', json.dumps(endpoint))
    path.write_text(text + "\n" + section)
    return path


def line_of(path: Path, text: str) -> int:
    return next(i for i, line in enumerate(path.read_text().splitlines(), start=1) if line.startswith(text))


def test_a_fleet_file_with_security_on_and_a_missing_file_is_an_error_naming_the_field_and_its_line(
        tmp_path: Path) -> None:
    path = write_secure_text(tmp_path, '[zenoh.security]\ncredentials_dir = "nowhere"\n')
    with pytest.raises(ConfigError) as err:
        load_fleet(path)
    assert err.value.field == "zenoh.security.credentials_dir" and err.value.line == line_of(path, "credentials_dir")
    assert "nowhere: no such folder" in str(err.value) and str(err.value).startswith(f"{path}:")

    (tmp_path / "creds").mkdir()
    section = ('[zenoh.security]\ncredentials_dir = "creds"\ntls = true\nca_file = "creds/ca.pem"\n'
               'router_cert_file = "r.pem"\nrouter_key_file = "r.key"\n')
    path = write_secure_text(tmp_path, section, endpoint="tls/127.0.0.1:30150")
    with pytest.raises(ConfigError) as err:
        load_fleet(path)
    assert err.value.field == "zenoh.security.ca_file" and err.value.line == line_of(path, "ca_file")

    (tmp_path / "creds" / "ca.pem").write_text("x")
    fleet = load_fleet(path)  # the folder and the CA exist; each process's own file is checked where it runs
    with pytest.raises(ConfigError) as err:
        NeighbourLink(1, fleet)
    assert err.value.field == "zenoh.security.credentials_dir" and err.value.line == line_of(path, "credentials_dir")
    assert "vehicle1.cred: no such file" in str(err.value)
    with pytest.raises(ConfigError) as err:
        fleet.zenoh_security.router_session(fleet.key_prefix(), fleet.system_ids, fleet.leader_system_id)
    assert "users.txt: no such file" in str(err.value)
    router = subprocess.run([sys.executable, "-m", "gcs_tools.fleet.router", "--fleet", str(path)], capture_output=True,
                            text=True, timeout=60, cwd=ROOT)
    assert router.returncode == 1 and f":{line_of(path, 'credentials_dir')}: zenoh.security.credentials_dir" \
        in router.stderr


@pytest.mark.parametrize(("section", "endpoint", "field", "message"), [
    ('acl = true\n', "tcp/127.0.0.1:30150", "zenoh.security.acl", "needs credentials_dir"),
    ('tls = true\nca_file = "ca.pem"\n', "tls/127.0.0.1:30150", "zenoh.security.router_cert_file", "missing required"),
    ('ca_file = "ca.pem"\n', "tcp/127.0.0.1:30150", "zenoh.security.ca_file", "tls is not true"),
    ('tls = false\n', "tls/127.0.0.1:30150", "zenoh.connect", "tls/ needs [zenoh.security] tls = true"),
    ('tls = true\nca_file = "a"\nrouter_cert_file = "b"\nrouter_key_file = "c"\n', "tcp/127.0.0.1:30150",
     "zenoh.connect", "must be tls/HOST:PORT"),
    ('credentials = "x"\n', "tcp/127.0.0.1:30150", "zenoh.security.credentials", "unknown field"),
])
def test_inconsistent_security_settings_are_errors_naming_the_field(tmp_path: Path, section: str, endpoint: str,
                                                                     field: str, message: str) -> None:
    path = write_secure_text(tmp_path, "[zenoh.security]\n" + section, endpoint)
    with pytest.raises(ConfigError) as err:
        load_fleet(path, check_security_files=False)
    assert err.value.field == field and message in err.value.message


def test_the_generator_writes_every_file_0600_with_distinct_passwords_and_never_overwrites(tmp_path: Path) -> None:
    scenario = idle_scenario(tmp_path / "idle3.toml", 3)
    fleet_path = write_fleet_file(tmp_path / "fleet.toml", str(scenario), name="sec", zenoh_port=30160)
    secrets = tmp_path / "secrets"

    def secure(*extra: str) -> subprocess.CompletedProcess:
        return subprocess.run([sys.executable, "-m", "gcs_tools.cli.fleet", "secure", str(secrets), "--fleet",
                               str(fleet_path), *extra], capture_output=True, text=True, timeout=60, cwd=ROOT)

    first = secure()
    assert first.returncode == 0, first.stderr
    names = sorted(p.name for p in secrets.iterdir())
    assert names == sorted(["users.txt", "router.cred", "leader.cred", "vehicle1.cred", "vehicle2.cred",
                            "vehicle3.cred", "ca.pem", "router.pem", "router.key"])
    assert {stat.S_IMODE(p.stat().st_mode) for p in secrets.iterdir()} == {0o600}
    assert stat.S_IMODE(secrets.stat().st_mode) == 0o700
    users = dict(line.split(":", 1) for line in (secrets / "users.txt").read_text().splitlines())
    assert len(users) == 5 and len(set(users.values())) == 5 and all(len(p) >= 32 for p in users.values())
    for user, password in users.items():
        assert read_credential(secrets / f"{user}.cred") == (user, password)
    assert 'connect = ["tls/127.0.0.1:30160"]' in first.stdout and 'credentials_dir = "secrets"' in first.stdout
    before = {p.name: p.read_bytes() for p in secrets.iterdir()}
    again = secure()
    assert again.returncode == 2 and "not overwritten" in again.stderr
    assert {p.name: p.read_bytes() for p in secrets.iterdir()} == before
    assert "[zenoh.security]" not in fleet_path.read_text()  # printed, not applied
    (secrets / "users.txt").unlink()
    assert secure().returncode == 2  # one file missing: the others are still not overwritten
    assert {p.name: p.read_bytes() for p in secrets.iterdir()} == {k: v for k, v in before.items() if k != "users.txt"}


def test_the_router_certificate_names_the_connect_hosts_and_is_issued_by_the_generated_ca(tmp_path: Path) -> None:
    from cryptography import x509

    scenario = idle_scenario(tmp_path / "idle1.toml", 1)
    fleet_path = write_fleet_file(tmp_path / "fleet.toml", str(scenario), name="sec", zenoh_port=30170)
    fleet_path.write_text(fleet_path.read_text().replace('connect = ["tcp/127.0.0.1:30170"]',
                                                         'connect = ["tcp/router.example:30170", "tcp/[::1]:30170"]'))
    secure_fleet(fleet_path, tmp_path / "s", apply=True)
    fleet = load_fleet(fleet_path)
    assert fleet.zenoh_connect == ("tls/router.example:30170", "tls/[::1]:30170")
    cert = x509.load_pem_x509_certificate((tmp_path / "s" / "router.pem").read_bytes())
    ca = x509.load_pem_x509_certificate((tmp_path / "s" / "ca.pem").read_bytes())
    names = cert.extensions.get_extension_for_class(x509.SubjectAlternativeName).value
    assert names.get_values_for_type(x509.DNSName) == ["router.example", "localhost"]
    assert [str(ip) for ip in names.get_values_for_type(x509.IPAddress)] == ["::1", "127.0.0.1"]
    cert.verify_directly_issued_by(ca)
    assert ca.extensions.get_extension_for_class(x509.BasicConstraints).value.ca


CACHING = ("2026-01-01T00:00:00.000001Z TRACE rx-1 ThreadId(09) demux{{zid=aa}}: "
           "zenoh::net::routing::interceptor::access_control: ACL ({flow}): caching permissions for `{key}` ...")
DECISION = ("2026-01-01T00:00:00.000002Z TRACE rx-1 ThreadId(09) demux{{zid=aa}}: "
            "zenoh::net::routing::interceptor::access_control: {zid} on Interface(lo)+Username({user})+"
            "Transport(Tcp)+{zid} is {verdict} to {action} ({flow}) on {key}")
CACHED = ("2026-01-01T00:00:00.000003Z TRACE rx-1 ThreadId(09) demux{{zid=aa}}: "
          "\x1b[2mzenoh::net::routing::interceptor::access_control\x1b[0m: Using cached result: {zid} is "
          "{verdict} to {action} ({flow}) on {key}")


def test_the_audit_counts_denied_messages_but_not_the_permissions_zenoh_caches_for_a_declared_key() -> None:
    import io

    out = io.StringIO()
    audit = AclAudit(out, verbose_first=2)
    zid, key = "e8875db9" + "0" * 24, "heliform/sec/vehicle/2/state"
    audit.feed(CACHING.format(flow="ingress", key=key))
    for action in ("Query", "Reply", "Put", "Delete", "Declare/Undeclare Subscriber", "Declare/Undeclare Queryable",
                   "Declare/Undeclare Liveliness Token", "Liveliness Query", "Declare Liveliness Subscriber"):
        audit.feed(DECISION.format(zid=zid, user="vehicle5", verdict="unauthorized", action=action, flow="ingress",
                                   key=key))
    assert audit.total == 0 and audit.sessions == {zid: "vehicle5"}
    for _ in range(100):
        audit.feed(CACHED.format(zid=zid, verdict="unauthorized", action="Put", flow="ingress", key=key))
        audit.feed(CACHED.format(zid=zid, verdict="authorized", action="Put", flow="egress", key=key))
    audit.feed(DECISION.format(zid=zid, user="vehicle5", verdict="unauthorized", action="Put", flow="ingress",
                               key=key))  # an uncached put right after the burst: a message
    assert audit.denied == {("vehicle5", "put", "ingress", key): 101}
    lines = out.getvalue().splitlines()
    assert lines[0] == "router: session e8875db9 is vehicle5 (tcp, lo)"
    assert [line.rsplit(", ", 1)[1] for line in lines[1:]] == ["1 so far", "2 so far", "10 so far", "100 so far"]
    assert audit.summary() == f"router: access control denied 101 messages: 101 put on {key} by vehicle5"


def test_compose_secure_writes_a_tls_fleet_for_the_router_service_and_reuses_its_secrets(tmp_path: Path) -> None:
    from cryptography import x509

    from gcs_tools.fleet.compose import write_compose

    written = write_compose(tmp_path / "compose.yaml", 2, build_context=None, secure=True)
    secrets = tmp_path / "fleet" / "zenoh-secure"
    assert written[-1] == secrets
    fleet = load_fleet(tmp_path / "fleet" / "fleet.toml")
    assert fleet.zenoh_connect == ("tls/router:7447",) and fleet.zenoh_router_listen == ("tls/0.0.0.0:7447",)
    assert fleet.zenoh_security.acl and fleet.zenoh_security.tls
    fleet.zenoh_security.check_files(fleet.system_ids, fleet.leader_system_id)
    cert = x509.load_pem_x509_certificate((secrets / "router.pem").read_bytes())
    names = cert.extensions.get_extension_for_class(x509.SubjectAlternativeName).value
    assert names.get_values_for_type(x509.DNSName) == ["router", "localhost"]
    before = (secrets / "ca.pem").read_bytes()
    write_compose(tmp_path / "compose.yaml", 2, build_context=None, secure=True)
    assert (secrets / "ca.pem").read_bytes() == before
    assert load_fleet(tmp_path / "fleet" / "fleet.toml").zenoh_connect == ("tls/router:7447",)
