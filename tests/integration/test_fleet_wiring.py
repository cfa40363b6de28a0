"""Fleet files for other wirings than loopback: the world's bind address, service names as hosts."""

from __future__ import annotations

import pytest

from gcs_tools.fleet.launcher import Wiring, write_fleet_file
from heliform.config import ConfigError, Table
from heliform.fleet import load_fleet, parse_fleet
from tests.support import ROOT


def fleet_text(world: str) -> str:
    return f'[fleet]\nscenario = "paper"\n\n[world]\n{world}\n'


def test_the_world_binds_its_host_unless_a_listen_host_is_given() -> None:
    same = parse_fleet(Table.from_text(fleet_text('host = "10.0.0.5"'), "F.toml"), ROOT)
    assert (same.world_host, same.world_listen_host) == ("10.0.0.5", "10.0.0.5")
    split = parse_fleet(Table.from_text(fleet_text('host = "world"\nlisten_host = "0.0.0.0"'), "F.toml"), ROOT)
    assert (split.world_host, split.world_listen_host) == ("world", "0.0.0.0")


@pytest.mark.parametrize("line", ['listen_host = ""', 'host = "a b"'])
def test_an_empty_or_spaced_world_host_is_refused_with_its_line(line: str) -> None:
    with pytest.raises(ConfigError) as info:
        parse_fleet(Table.from_text(fleet_text(line), "F.toml"), ROOT)
    assert "F.toml:5" in str(info.value) and "host name or address" in str(info.value)


def test_a_fleet_file_written_with_service_names_loads_with_them(tmp_path) -> None:
    wiring = Wiring("world", "0.0.0.0", "router", "0.0.0.0", "gcs", "0.0.0.0")
    path = write_fleet_file(tmp_path / "fleet.toml", "paper", wiring=wiring, extra_gcs_endpoints=("udp:rec:14530",),
                            params_dir="/var/lib/x")
    fleet = load_fleet(path)
    assert (fleet.world_host, fleet.world_listen_host, fleet.gcs_bind_host) == ("world", "0.0.0.0", "0.0.0.0")
    assert fleet.zenoh_connect == ("tcp/router:7447",) and fleet.zenoh_router_listen == ("tcp/0.0.0.0:7447",)
    assert fleet.gcs_addresses == (("gcs", 14550), ("rec", 14530))
    assert str(fleet.params_dir) == "/var/lib/x"
