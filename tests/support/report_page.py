"""Reading a run record in tests: the tlogs with pymavlink, report.html as an HTML document."""

from __future__ import annotations

import base64
import html.parser
from pathlib import Path

from pymavlink import mavutil

__all__ = ["assert_figures_embedded", "heartbeats", "read_page"]


def heartbeats(tlog: Path) -> list:
    log = mavutil.mavlink_connection(str(tlog))
    found = []
    while (msg := log.recv_match(type="HEARTBEAT")) is not None:
        found.append(msg)
    return found


class _Page(html.parser.HTMLParser):
    VOID = frozenset({"meta", "img", "br", "hr", "link", "input"})

    def __init__(self) -> None:
        super().__init__()
        self.open: list[str] = []
        self.images: list[str] = []
        self.ended_by = ""
        self._in_ended = False
        self.errors: list[str] = []

    def handle_starttag(self, tag, attrs) -> None:
        attrs = dict(attrs)
        if tag == "img":
            self.images.append(attrs["src"])
        if tag not in self.VOID:
            self.open.append(tag)
        self._in_ended = attrs.get("id") == "ended-by"

    def handle_endtag(self, tag) -> None:
        if not self.open or self.open.pop() != tag:
            self.errors.append(f"unbalanced </{tag}>")
        self._in_ended = False

    def handle_data(self, data) -> None:
        if self._in_ended:
            self.ended_by += data


def read_page(path: Path) -> _Page:
    page = _Page()
    page.feed(path.read_text(encoding="utf-8"))
    page.close()
    assert not page.errors and not page.open, (page.errors, page.open)
    return page


def assert_figures_embedded(page: _Page, plots: list[str], out: Path) -> None:
    """Each figure of ``plots`` (file names in ``out``) is in the page, in order, as the PNG file's own bytes."""
    assert len(page.images) == len(plots)
    for src, name in zip(page.images, plots, strict=True):
        assert src.startswith("data:image/png;base64,")
        assert base64.b64decode(src.split(",", 1)[1]) == (out / name).read_bytes()
