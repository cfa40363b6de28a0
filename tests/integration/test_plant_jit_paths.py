"""The numba-compiled plant and the plain-Python plant (HELIFORM_JIT=0) fly the same trajectory."""

from __future__ import annotations

import dataclasses
import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from heliform import jit


def trajectory() -> np.ndarray:
    """0.5 s of open-loop flight through every plant kernel; (501, 2, 12) states."""
    from heliform.airframe import load_airframe
    from sitl.disturbances import DrydenTurbulence, FilteredNoise, OneCosineGust, PaperGust, PaperTorque, Sum
    from sitl.fleet import FleetPlant
    from sitl.trim import hover_trim

    base = load_airframe()
    airframe = dataclasses.replace(
        base,
        drag_kg_per_m=0.6,
        servo_delay_s=0.01,
        T_M_slew_N_per_s=200.0,
        flap_slew_rad_per_s=2.0,
        flap_tau_s=0.07,
    )
    trim = hover_trim(base)
    n = 2
    x0 = np.stack([trim.state(p_ned=(0.0, 2.0 * i, -10.0)) for i in range(n)])
    x0[:, 9:12] = [[0.2, -0.1, 0.3], [-0.1, 0.2, 0.0]]
    disturbance = Sum(
        [
            PaperGust(),
            PaperTorque(),
            FilteredNoise([1.0, 1.0, 0.5], 1.5, n, seed=1),
            FilteredNoise([0.1, 0.1, 0.05], 1.5, n, seed=2, quantity="torque"),
            DrydenTurbulence(n, seed=3),
            OneCosineGust([1.0, 0.0, 0.5], 0.1, 0.2),
        ]
    )
    plant = FleetPlant([airframe] * n, x0, disturbance=disturbance)
    rng = np.random.default_rng(0)
    states = [plant.x.copy()]
    for _ in range(500):
        u = trim.inputs() + rng.normal(0.0, 1.0, (n, 4)) * [2.0, 0.3, 0.02, 0.02]
        plant.step(u)
        states.append(plant.x.copy())
    return np.array(states)


@pytest.mark.skipif(not jit.ENABLED, reason="numba is not installed: both paths are the Python one")
def test_python_path_flies_the_numba_trajectory_to_1e_12(tmp_path):
    out = tmp_path / "python.npy"
    here = Path(__file__).resolve().parent
    code = (
        "import sys, numpy as np; sys.path.insert(0, sys.argv[1]); "
        "from heliform import jit; assert not jit.ENABLED; "
        "from test_plant_jit_paths import trajectory; np.save(sys.argv[2], trajectory())"
    )
    env = os.environ | {"HELIFORM_JIT": "0"}
    subprocess.run([sys.executable, "-c", code, str(here), str(out)], env=env, check=True, timeout=120)
    python_path = np.load(out)
    numba_path = trajectory()
    assert numba_path.shape == (501, 2, 12)
    assert np.abs(numba_path[-1] - numba_path[0]).max() > 0.05  # it flew somewhere
    assert np.abs(python_path - numba_path).max() < 1e-12
