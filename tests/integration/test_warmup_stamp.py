"""``heli-fleet warmup`` in a real process stamps the cache it compiled into, and a fleet launch's
warm-up then skips its calls on that cache."""

from __future__ import annotations

import json
import os
import shutil
import subprocess
import sys

import pytest

from gcs_tools.fleet import warmup
from heliform import jit
from tests.support import ROOT

pytestmark = pytest.mark.skipif(not jit.ENABLED, reason="numba is not in use: there is nothing to stamp")


def test_heli_fleet_warmup_stamps_its_cache_and_a_launch_then_skips_the_calls(tmp_path, monkeypatch) -> None:
    cache = tmp_path / "numba"
    # a copy of this checkout's cache (the kernels load instead of compiling), minus its stamp
    shutil.copytree(os.environ["NUMBA_CACHE_DIR"], cache, ignore=shutil.ignore_patterns(warmup.STAMP))
    env = dict(os.environ, NUMBA_CACHE_DIR=str(cache))
    run = subprocess.run([sys.executable, "-m", "gcs_tools.cli.fleet", "warmup"], cwd=ROOT, env=env,
                         capture_output=True, text=True, timeout=600)
    assert run.returncode == 0, run.stderr
    assert "warmup: kernels of controller pid" in run.stdout and "kernels ready" in run.stdout
    stamp = json.loads((cache / warmup.STAMP).read_text())
    assert stamp["sources"] == jit._source_digest() and set(stamp["variants"]) == {"fmnndo", "no-observer", "no-nn",
                                                                                    "pid"}
    monkeypatch.setenv("NUMBA_CACHE_DIR", str(cache))
    lines: list[str] = []
    assert warmup.warm_up_kernels(lines.append, force=False)["stamped"] is True
    assert lines == [f"warmup: kernels already compiled in {cache}"]
