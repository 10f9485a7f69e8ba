"""The library keeps no arrow upward: importing clp loads no server or simulator."""

from __future__ import annotations

import subprocess
import sys


def test_importing_clp_loads_no_server_simulator_or_web_framework():
    code = (
        "import sys, clp, clp.baselines.dmp, clp.baselines.dtw, clp.c3d_import, clp.synthetic\n"
        "bad = [m for m in ('server', 'fastapi', 'viser', 'mujoco', 'pinocchio', 'matplotlib')"
        " if m in sys.modules]\n"
        "print(','.join(bad))\n"
    )
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    assert out.stdout.strip() == ""
