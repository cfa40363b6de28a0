"""The fleet launch's warm-up: a completed warm-up stamps numba's cache folder, and a launch that
finds a matching stamp skips the calls; any other stamp (or none) is not trusted."""

from __future__ import annotations

import json

import pytest

from gcs_tools.fleet import warmup
from heliform import jit

pytestmark = pytest.mark.skipif(not jit.ENABLED, reason="numba is not in use: there is nothing to stamp")


def test_a_cache_with_the_stamp_of_this_installation_skips_the_calls(tmp_path, monkeypatch) -> None:
    want = warmup._stamp(("fmnndo", "pid"))
    (tmp_path / warmup.STAMP).write_text(json.dumps(want))
    monkeypatch.setenv("NUMBA_CACHE_DIR", str(tmp_path))
    lines: list[str] = []
    result = warmup.warm_up_kernels(lines.append, ("pid",), force=False)
    assert result == {"backend": "numba", "seconds": 0.0, "cache": str(tmp_path), "stamped": True}
    assert lines == [f"warmup: kernels already compiled in {tmp_path}"]


@pytest.mark.parametrize(("change", "stamped"), [
    ({}, True),
    ({"variants": ["fmnndo"]}, False),             # warmed for fewer variants than the launch needs
    ({"sources": "0123456789abcdef"}, False),      # another version of the kernel sources
    ({"root": "/elsewhere/heliform"}, False),      # the same sources in another checkout: none of its entries
    ({"numba": "0.1.0"}, False),
    ({"python": "2.7.18"}, False),
])
def test_a_stamp_counts_only_for_the_same_sources_numba_python_and_enough_variants(tmp_path, change,
                                                                                    stamped) -> None:
    want = warmup._stamp(("fmnndo", "pid"))
    (tmp_path / warmup.STAMP).write_text(json.dumps(want | change))
    assert warmup._stamped(str(tmp_path), want) is stamped


@pytest.mark.parametrize("text", [None, "", "{not json", "[1, 2]"])
def test_a_missing_or_unreadable_stamp_means_the_calls_are_made(tmp_path, text) -> None:
    if text is not None:
        (tmp_path / warmup.STAMP).write_text(text)
    assert warmup._stamped(str(tmp_path), warmup._stamp(("fmnndo",))) is False
    assert warmup._stamped(None, warmup._stamp(("fmnndo",))) is False
