"""``ident.workflow.signal.warm_kinematics``: the derivatives' forward-kinematics and gait-rate
chunk programs compiled ahead (a warm-up lane of ``hipsim identify``), so that the calls that
follow compile neither program themselves."""

import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[2]

_SCRIPT = r"""
import sys
import jax, numpy as np
from ident.core.runtime import enable_compile_cache
enable_compile_cache()
from ident.model.params import default_params
from ident.model.transmission import screw_states
from ident.workflow.signal import gait_rates, screw_to_gait, warm_kinematics

p = default_params()
q = np.stack([0.2 * np.sin(np.linspace(0, 3, 50)), 0.1 * np.cos(np.linspace(0, 3, 50)),
              0.05 * np.sin(np.linspace(0, 6, 50))], axis=1)
theta = np.asarray(screw_states(p, q, np.zeros_like(q))[0])
if sys.argv[1] == "warm":
    warm_kinematics(p)
names = []
jax.monitoring.register_event_duration_secs_listener(
    lambda e, d, **kw: names.append(str(kw.get("fun_name", "")))
    if e == "/jax/core/compile/backend_compile_duration" else None)
misses = []
jax.monitoring.register_event_listener(
    lambda e, **kw: misses.append(e) if e == "/jax/compilation_cache/cache_misses" else None)
q_fk, _ = screw_to_gait(p, theta)
qd, qdd = gait_rates(p, q_fk, np.ones_like(theta), np.zeros_like(theta))
assert np.max(np.abs(q_fk - q)) < 1e-9, np.max(np.abs(q_fk - q))
print(len(misses))
"""


@pytest.mark.slow
def test_the_calls_after_the_warm_up_compile_neither_program(tmp_path):
    def misses(mode):
        env = {"HIPSIM_COMPILE_CACHE": str(tmp_path / mode), "PATH": "/usr/bin:/bin",
               "HOME": str(tmp_path)}
        r = subprocess.run([sys.executable, "-c", _SCRIPT, mode], cwd=ROOT, env=env,
                           capture_output=True, text=True, timeout=300)
        assert r.returncode == 0, r.stderr[-2000:]
        return int(r.stdout.split()[-1])

    cold, warmed = misses("cold"), misses("warm")
    # the two chunk programs (forward kinematics, gait rates) are new to the cold calls and
    # were compiled (and cached) by the warm-up before the warmed ones
    assert cold >= 2 and warmed <= cold - 2, (cold, warmed)
