"""The compiled (numba) and plain-Python paths of the controller give the same flight."""

from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from heliform import jit

SCRIPT = r"""
import json, sys
import numpy as np
from heliform import jit
from heliform.scenario import load_scenario
from gcs_tools.sim.inprocess import run_inprocess
from heliform.config import Table
from heliform.controller_config import load_controller_config
variant, adaptive = sys.argv[1].split("+")[0], sys.argv[1].endswith("+adaptive")
config = None
if adaptive:  # theory 5.7: the adaptive outer observer and the filter bound that follows it
    text = ("[outer.observer]\nadapt_rate = 60.0\nadapt_leak = 10.0\nadapt_band = 0.01\nadapt_max = 12.0\n"
            "[filter]\nscale_max = 4.0\n")
    config = load_controller_config(Table.from_text(text, source="adaptive"), variant)
rec = run_inprocess(load_scenario("paper"), variant, duration_s=0.5, config=config)
np.save(sys.argv[2], rec.x)
print(json.dumps({"backend": jit.backend()}))
"""


def fly(tmp_path: Path, variant: str, jit_on: bool) -> np.ndarray:
    env = dict(os.environ, HELIFORM_JIT="1" if jit_on else "0")
    path = tmp_path / f"{variant}-{jit_on}.npy"
    result = subprocess.run([sys.executable, "-c", SCRIPT, variant, str(path)], capture_output=True, text=True,
                            env=env, timeout=600)
    assert result.returncode == 0, result.stderr
    assert json.loads(result.stdout)["backend"] == ("numba" if jit_on else "python")
    return np.load(path)


@pytest.mark.skipif(not jit.ENABLED, reason="numba not installed")
@pytest.mark.parametrize("variant", ["fmnndo", "pid", "fmnndo+adaptive"])
def test_python_and_numba_controllers_fly_the_same_first_half_second(tmp_path: Path, variant: str) -> None:
    compiled = fly(tmp_path, variant, True)
    plain = fly(tmp_path, variant, False)
    assert compiled.shape == plain.shape == (500, 4, 12)
    # Same source, IEEE arithmetic on both paths: only libm-level differences may appear.
    np.testing.assert_allclose(plain, compiled, rtol=0, atol=1e-9)
