"""The heliform MAVLink dialect: generated from its XML, ids of its own, every message round-trips."""

from __future__ import annotations

import math
import re
from pathlib import Path

import pymavlink
import pytest

from heliform.mavlink import heliform_dialect as d
from heliform.mavlink.generate import DIALECT_XML, GENERATED, generate_source

HELIFORM_MESSAGES = {
    "HELIFORM_FORMATION_SLOT": dict(target_system=3, target_component=1, formation_id=7, vehicle_id=2, slot_count=4,
                                    north=-4.5, east=4.25, down=0.5, in_neighbours=0b1001, leader_link=1),
    "HELIFORM_FORMATION_COMMIT": dict(target_system=0, target_component=0, formation_id=65535, slot_count=4,
                                      leader_system_id=100, activation_time_usec=123_456_789_012, transition_s=6.5),
    "HELIFORM_FORMATION_CANCEL": dict(target_system=2, target_component=1, formation_id=9),
    "HELIFORM_FORMATION_ACK": dict(formation_id=9, op=1, result=2, reason=4, detail=0b1100,
                                   activation_time_usec=2**40 + 1, target_system=255, target_component=190),
    "HELIFORM_FORMATION_STATUS": dict(time_usec=2**33 + 17, formation_id=3, pending_id=4, activation_time_usec=99,
                                      formation_error=0.125, consensus_error=math.nan, outer_disturbance=1.5,
                                      inner_disturbance=0.25, slot_north=-4.0, slot_east=-4.0, slot_down=0.0,
                                      in_neighbours=0b10, neighbour_age_max=10, flags=0x1F, neighbours=1,
                                      leader_link=0, mode=4),
}


def test_regenerating_the_dialect_from_its_xml_gives_the_checked_in_module() -> None:
    assert generate_source() == GENERATED.read_text(), "run python -m heliform.mavlink.generate"


def test_no_dialect_shipped_with_pymavlink_uses_the_heliform_ids() -> None:
    ours = {int(i) for i in re.findall(r'<message id="(\d+)" name="HELIFORM_', DIALECT_XML.read_text())}
    our_cmds = {int(v) for v in re.findall(r'<entry value="(\d+)" name="MAV_CMD_HELIFORM', DIALECT_XML.read_text())}
    assert len(ours) == 5 and len(our_cmds) == 2
    shipped = Path(pymavlink.__file__).parent / "dialects" / "v20"
    for xml in shipped.glob("*.xml"):
        text = xml.read_text(errors="replace")
        assert not ours & {int(i) for i in re.findall(r'<message id="(\d+)"', text)}, xml.name
        assert not our_cmds & {int(v) for v in re.findall(r'<entry value="(\d+)" name="MAV_CMD_', text)}, xml.name


@pytest.mark.parametrize("name", sorted(HELIFORM_MESSAGES))
def test_every_heliform_message_survives_a_pack_and_parse_round_trip(name: str) -> None:
    fields = HELIFORM_MESSAGES[name]
    cls = getattr(d, f"MAVLink_{name.lower()}_message")
    assert set(fields) == set(cls.fieldnames)
    sender = d.MAVLink(None, srcSystem=4, srcComponent=1)
    data = cls(**fields).pack(sender)
    parsed = d.MAVLink(None).parse_buffer(data)
    assert len(parsed) == 1 and parsed[0].get_type() == name
    assert parsed[0].get_srcSystem() == 4
    for key, value in fields.items():
        got = getattr(parsed[0], key)
        if isinstance(value, float) and math.isnan(value):
            assert math.isnan(got)
        else:
            assert got == pytest.approx(value), key


def test_the_dialect_still_parses_common_messages_such_as_a_heartbeat() -> None:
    data = d.MAVLink_heartbeat_message(4, 0, 128, 3, 4, 3).pack(d.MAVLink(None, srcSystem=2, srcComponent=1))
    (msg,) = d.MAVLink(None).parse_buffer(data)
    assert msg.get_type() == "HEARTBEAT" and msg.custom_mode == 3 and msg.get_srcSystem() == 2


def test_the_standard_modes_messages_are_development_xmls_own_definitions() -> None:
    shipped = (Path(pymavlink.__file__).parent / "dialects" / "v20" / "development.xml").read_text()
    ours = DIALECT_XML.read_text()
    for name in ("AVAILABLE_MODES", "CURRENT_MODE", "AVAILABLE_MODES_MONITOR"):
        pattern = rf'<message id="\d+" name="{name}">.*?</message>'
        assert re.search(pattern, ours, re.S).group(0) == re.search(pattern, shipped, re.S).group(0), name
