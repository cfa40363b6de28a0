"""Fixtures and the test tiers.

Tiers by folder (``docs/testing.md``): ``tests/unit`` (pure code: no processes, no sockets),
``tests/integration`` (real sockets and single processes), ``tests/system`` (whole fleets, network
namespaces, browsers). Each test gets its tier's marker, so ``python -m pytest -m unit`` is the
quick loop.
"""

from __future__ import annotations

import os
import subprocess
import sys
from pathlib import Path

import pytest

from tests.support import ROOT, reaped, scenario_run

__all__ = ["ROOT", "reaped", "scenario_run"]

TIERS = ("unit", "integration", "system")
#: markers whose tests the default run leaves out
OPT_IN = ("interop", "load", "docker", "faults")


def pytest_sessionstart(session: pytest.Session) -> None:
    """Write the project's bytecode once, when this Python does not write it itself.

    With ``PYTHONDONTWRITEBYTECODE`` set (some CI images set it), every process the suite starts
    (each fleet has seven) would compile the project's hundred-odd modules from source again, about
    0.6 s of CPU each; Python still reads ``__pycache__`` files that exist, so they are written here.
    """
    if sys.dont_write_bytecode:
        import compileall

        for package in ("heliform", "fcs", "sitl", "gcs_tools", "tests"):
            compileall.compile_dir(ROOT / package, quiet=1)


def pytest_collection_modifyitems(config: pytest.Config, items: list[pytest.Item]) -> None:
    for item in items:
        tier = Path(str(item.fspath)).parent.name
        if tier in TIERS:
            item.add_marker(getattr(pytest.mark, tier))
    # Opt-in tiers that take minutes of fleets, clients or containers each: `-m interop`, `-m load`,
    # `-m docker`, `-m faults` (CI runs each as a step of its own).
    if not config.option.markexpr:
        kept = [item for item in items if not any(item.get_closest_marker(m) for m in OPT_IN)]
        if len(kept) != len(items):
            config.hook.pytest_deselected(items=[item for item in items if item not in kept])
            items[:] = kept


@pytest.fixture
def run_cli():
    """Run a console entry point as a real subprocess; return the CompletedProcess."""

    def run(*args: str, timeout: float = 300, env: dict | None = None) -> subprocess.CompletedProcess:
        full_env = dict(os.environ)
        full_env.update(env or {})
        return subprocess.run(
            [sys.executable, "-m", *args], capture_output=True, text=True, timeout=timeout, env=full_env, cwd=ROOT
        )

    return run
