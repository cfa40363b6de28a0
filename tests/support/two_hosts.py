"""Two "hosts" on one machine: network namespaces joined by veth pairs (needs root and iproute2).

- the **radio** (198.18.20.0/30): what the hosts' Zenoh routers talk over, i.e. all neighbour
  traffic between them;
- the **simulation backplane** (198.18.21.0/30): for a fleet with one world, the plant links of
  host B's flight controllers to the world on host A. It stands for physics, not for a network
  between vehicles. A fleet with a world per host does not use it.

Addresses are in 198.18.0.0/15 (RFC 2544 benchmarking): nothing leaves the namespaces.
"""

from __future__ import annotations

import os
import subprocess

__all__ = ["RADIO_A", "RADIO_B", "SIM_A", "SIM_B", "TwoHosts"]

RADIO_A, RADIO_B = "198.18.20.1", "198.18.20.2"
SIM_A, SIM_B = "198.18.21.1", "198.18.21.2"


def _ip(*args: str) -> None:
    subprocess.run(["ip", *args], check=True, capture_output=True, text=True)


class TwoHosts:
    """Namespaces ``<tag>a`` and ``<tag>b`` with the radio and the backplane veth pairs."""

    def __init__(self) -> None:
        tag = f"hm{os.getpid() % 100000}"
        self.a, self.b = f"{tag}a", f"{tag}b"
        self.radio_a = f"{tag}ra"
        try:
            for ns in (self.a, self.b):
                _ip("netns", "add", ns)
                _ip("-n", ns, "link", "set", "lo", "up")
            for end_a, end_b, addr_a, addr_b in ((f"{tag}ra", f"{tag}rb", RADIO_A, RADIO_B),
                                                 (f"{tag}sa", f"{tag}sb", SIM_A, SIM_B)):
                _ip("link", "add", end_a, "type", "veth", "peer", "name", end_b)
                _ip("link", "set", end_a, "netns", self.a)
                _ip("link", "set", end_b, "netns", self.b)
                _ip("-n", self.a, "addr", "add", f"{addr_a}/30", "dev", end_a)
                _ip("-n", self.b, "addr", "add", f"{addr_b}/30", "dev", end_b)
                _ip("-n", self.a, "link", "set", end_a, "up")
                _ip("-n", self.b, "link", "set", end_b, "up")
        except BaseException:
            self.remove()
            raise

    def radio(self, up: bool) -> None:
        """Bring the radio link down (both ends lose carrier) or up again."""
        _ip("-n", self.a, "link", "set", self.radio_a, "up" if up else "down")

    def remove(self) -> None:
        for ns in (self.a, self.b):
            subprocess.run(["ip", "netns", "del", ns], capture_output=True)
