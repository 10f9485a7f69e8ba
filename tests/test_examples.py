"""Every script in examples/ runs with no arguments (or an output path) and says what it did."""

from __future__ import annotations

import importlib.util
import os
import re
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

EXAMPLES = Path(__file__).resolve().parents[1] / "examples"

needs_matplotlib = pytest.mark.skipif(
    importlib.util.find_spec("matplotlib") is None, reason="matplotlib is not installed"
)


def run(script: str, *args: str) -> str:
    """Run an example in a fresh interpreter; its stdout (the test fails on a non-zero exit)."""
    env = {**os.environ, "MPLBACKEND": "Agg"}
    out = subprocess.run(
        [sys.executable, str(EXAMPLES / script), *args],
        capture_output=True,
        text=True,
        env=env,
        timeout=120,
    )
    assert out.returncode == 0, out.stderr
    return out.stdout


def test_every_example_is_numbered_and_has_a_docstring_and_a_test():
    scripts = sorted(p.name for p in EXAMPLES.glob("*.py"))
    assert scripts == [
        "01_fit_and_rollout.py",
        "02_fit_your_csvs.py",
        "03_recognize.py",
        "04_plot_signals.py",
    ]
    for name in scripts:
        text = (EXAMPLES / name).read_text()
        assert text.startswith('"""'), name


def test_01_fit_and_rollout_reaches_near_the_new_goal():
    out = run("01_fit_and_rollout.py")
    closest = float(re.search(r"closest approach to the goal: ([\d.]+) mm", out).group(1))
    lift = float(re.search(r"largest lift above the straight line: ([\d.]+) cm", out).group(1))
    assert closest < 10.0
    assert lift > 5.0  # the demonstrations' 10-cm arc, carried to a new start and goal
    assert re.search(r"end error: [\d.]+ mm", out)


@needs_matplotlib
def test_01_plots_into_a_png(tmp_path):
    out = run("01_fit_and_rollout.py", "--plot", str(tmp_path / "rollout.png"))
    assert (tmp_path / "rollout.png").read_bytes().startswith(b"\x89PNG")
    assert "saved" in out


def test_02_fits_its_own_csvs_with_no_arguments():
    out = run("02_fit_your_csvs.py")
    assert out.count("read demo_") == 4
    strays = [float(m) for m in re.findall(r"path within ([\d.]+) mm", out)]
    assert len(strays) == 4 and max(strays) < 20.0


def test_02_fits_the_csvs_it_is_given(tmp_path):
    t = np.arange(0.0, 1.6, 0.01)
    s = np.clip((t - 0.3) / 1.0, 0, 1)
    s = s**3 * (10 - 15 * s + 6 * s**2)
    paths = []
    for i in range(3):
        x = np.column_stack([0.4 - 0.3 * s + 0.01 * i, 0.2 * s, 0.1 * np.sin(np.pi * s)])
        path = tmp_path / f"mine_{i}.csv"
        np.savetxt(path, np.column_stack([t, x]), delimiter=",", header="t,x,y,z", comments="")
        paths.append(str(path))
    out = run("02_fit_your_csvs.py", *paths)
    assert "read mine_2.csv: 160 samples of 3-D" in out
    assert out.count("path within") == 3


def test_02_names_a_bad_csv(tmp_path):
    bad = tmp_path / "bad.csv"
    bad.write_text("time,a,b\n0,1,2\n")
    out = subprocess.run(
        [sys.executable, str(EXAMPLES / "02_fit_your_csvs.py"), str(bad), str(bad)],
        capture_output=True,
        text=True,
        timeout=120,
    )
    assert out.returncode == 1
    assert "needs the columns t, x, y[, z]" in out.stderr


def test_03_recognizes_the_new_reach():
    out = run("03_recognize.py")
    assert "hypotheses: over(cup), over(box), around(cup), around(box); Υ = 4.0" in out
    assert re.search(r"decision: around\(box\) at t = [\d.]+ s", out)


@needs_matplotlib
def test_04_saves_the_signals_plot(tmp_path):
    png = tmp_path / "signals.png"
    out = run("04_plot_signals.py", str(png))
    assert png.read_bytes().startswith(b"\x89PNG")
    assert "decision: over(cup)" in out
    assert f"saved {png}" in out
