"""Plot the recognition signals of an observed reach over time into a PNG.

The setting of ``03_recognize.py`` (two actions, ``over`` and ``around``, on two
objects), recognized in one call: ``Recognizer.recognize`` feeds the whole
observation causally, as sample by sample, and returns the signals after
every sample. The observation is an ``over`` reach to the cup with the hand
hidden for 0.15 s mid-way (NaN rows, as a tracker reports an occluded
marker; nothing is added to the errors then). The figure shows the hand's
height and each hypothesis' signal rs over time, with the onset and the
decision marked. Needs matplotlib (``pip install clp-game[report]``); the
PNG goes to the path given, by default into a temporary folder.
"""

from __future__ import annotations

import argparse
import sys
import tempfile
from pathlib import Path

import numpy as np

from clp import Recognizer, fit_actions
from clp.synthetic import minimum_jerk

DT = 0.01
OBJECTS = {"cup": np.array([0.1, 0.2, 0.0]), "box": np.array([0.1, -0.2, 0.0])}
SWINGS = {"over": np.array([0.0, 0.0, 0.12]), "around": np.array([0.12, 0.0, 0.0])}
APPROACH = np.array([0.05, 0.0, 0.0])


def reach(start, goal, swing, duration: float, rest: float = 0.3) -> tuple[np.ndarray, np.ndarray]:
    """(t, x) of a minimum-jerk reach bent by ``swing`` (m), with rests; x shape (n, 3)."""
    t = np.arange(0.0, duration + 2 * rest, DT)
    s = minimum_jerk((t - rest) / duration)[:, None]
    return t, start + s * (goal - start) + np.sin(np.pi * s) * swing


def main() -> int:
    default = Path(tempfile.gettempdir()) / "clp_signals.png"
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("png", nargs="?", type=Path, default=default, help=f"default {default}")
    args = parser.parse_args()
    try:
        import matplotlib

        matplotlib.use("Agg")
        import matplotlib.pyplot as plt
    except ImportError:
        print("matplotlib is not installed: pip install clp-game[report]", file=sys.stderr)
        return 1

    rng = np.random.default_rng(0)
    demos: dict[str, list[np.ndarray]] = {}
    objects: dict[str, list[np.ndarray]] = {}
    for action, swing in SWINGS.items():
        for i in range(6):
            where = OBJECTS["cup" if i % 2 else "box"]
            start = np.array([0.45, 0.0, 0.1]) + rng.normal(0, 0.03, 3)
            _, x = reach(start, where + APPROACH, swing, rng.uniform(0.9, 1.2))
            demos.setdefault(action, []).append(x + rng.normal(0, 0.0005, x.shape))
            objects.setdefault(action, []).append(where)
    recognizer = Recognizer(fit_actions(demos, times=DT, objects=objects), OBJECTS)

    t, x = reach(np.array([0.42, -0.03, 0.08]), OBJECTS["cup"] + APPROACH, SWINGS["over"], 1.1)
    hidden = (t > 0.45) & (t < 0.6)
    x[hidden] = np.nan
    result = recognizer.recognize(t, x)

    fig, (top, bottom) = plt.subplots(2, 1, sharex=True, figsize=(7, 5))
    top.plot(t, x[:, 2], color="k")
    top.axvspan(0.45, 0.6, color="0.85", label="hand hidden")
    top.set(ylabel="hand height z (m)")
    top.legend(loc="upper right")
    for label, rs in zip(result.labels, result.signals.T, strict=True):
        bottom.plot(t, rs, lw=2, label=label)
    for ax in (top, bottom):
        if result.onset_time is not None:
            ax.axvline(result.onset_time, color="0.5", ls=":")
        if result.decision is not None:
            ax.axvline(result.decision.t, color="k", ls="--")
    title = "no decision" if result.decision is None else f"decision {result.decision.label}"
    bottom.set(xlabel="t (s)", ylabel="recognition signal rs", ylim=(-0.02, 1.02), title=title)
    bottom.legend(loc="center right")
    fig.tight_layout()
    args.png.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(args.png, dpi=100)
    if result.decision is not None:
        print(f"decision: {result.decision.label} at t = {result.decision.t:.2f} s")
    print(f"saved {args.png}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
