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


def test_the_version_is_the_installed_distributions():
    from importlib.metadata import version

    import clp

    assert clp.__version__ == version("clp-game")


def test_the_package_declares_its_type_hints_and_exports_the_array_api():
    from pathlib import Path

    import clp

    assert (Path(clp.__file__).parent / "py.typed").is_file()
    for name in ("ClosedLoopPrimitive", "Recognizer", "fit_actions", "assemble_model_set"):
        assert name in clp.__all__ and hasattr(clp, name)
