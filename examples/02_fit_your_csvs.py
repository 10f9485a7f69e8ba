"""Fit a Closed Loop Primitive to demonstrations stored as CSV files.

Each file is one demonstration: a header row and the columns ``t,x,y`` or
``t,x,y,z`` (seconds, metres; other columns are ignored), e.g. exported from a
motion-capture system or a robot's log. Give the files on the command line
(at least two); without arguments the script writes four synthetic
demonstrations (a reach that swings 8 cm to the side, in 2-D) into a
temporary folder and fits those. It prints what it read, the fitted
primitive's length scale and goal offset, and for every demonstration the
rollout from its start to its end point: how far the rollout's path strays
from the demonstration's (the largest distance to the nearest demonstrated
point) and how close it comes to the goal.
"""

from __future__ import annotations

import argparse
import sys
import tempfile
from pathlib import Path

import numpy as np

from clp import ClosedLoopPrimitive
from clp.synthetic import minimum_jerk


def read_csv(path: Path) -> tuple[np.ndarray, np.ndarray]:
    """(t, positions) of one CSV with a header naming t, x, y and optionally z."""
    table = np.genfromtxt(path, delimiter=",", names=True, dtype=float)
    names = table.dtype.names or ()
    if "t" not in names or "x" not in names or "y" not in names:
        raise ValueError(f"{path}: needs the columns t, x, y[, z]; found {list(names)}")
    axes = ["x", "y", "z"] if "z" in names else ["x", "y"]
    return table["t"], np.column_stack([table[a] for a in axes])


def write_examples(folder: Path) -> list[Path]:
    """Four 2-D demonstrations at 100 Hz with 1 mm noise, written as CSVs; their paths."""
    rng = np.random.default_rng(1)
    paths = []
    for i in range(4):
        duration = rng.uniform(0.8, 1.2)
        t = np.arange(0.0, duration + 0.6, 0.01)
        s = minimum_jerk((t - 0.3) / duration)[:, None]
        start = np.array([0.4, -0.1]) + rng.normal(0, 0.02, 2)
        goal = np.array([0.0, 0.1]) + rng.normal(0, 0.005, 2)
        side = np.array([0.08, 0.08]) / np.sqrt(2)
        noise = rng.normal(0, 0.001, (len(t), 2))
        x = start + s * (goal - start) + np.sin(np.pi * s) * side + noise
        path = folder / f"demo_{i}.csv"
        np.savetxt(path, np.column_stack([t, x]), delimiter=",", header="t,x,y", comments="")
        paths.append(path)
    return paths


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("csv", nargs="*", type=Path, help="demonstrations (default: synthetic)")
    args = parser.parse_args()
    with tempfile.TemporaryDirectory(prefix="clp-csv-") as tmp:
        paths = args.csv or write_examples(Path(tmp))
        try:
            data = [read_csv(p) for p in paths]
            model = ClosedLoopPrimitive().fit([x for _, x in data], times=[t for t, _ in data])
        except (OSError, ValueError) as exc:
            print(f"error: {exc}", file=sys.stderr)
            return 1
    for path, (t, x) in zip(paths, data, strict=True):
        print(f"read {path.name}: {len(t)} samples of {x.shape[1]}-D over {t[-1] - t[0]:.2f} s")
    print(f"length scale {model.primitive.length_scale:.3f} m, "
          f"goal offset {model.goal_offset} m, "
          f"mean duration {model.mean_duration:.2f} s")  # fmt: skip
    for path, (_, x) in zip(paths, data, strict=True):
        seen = x[~np.isnan(x).any(axis=1)]
        rollout = model.rollout(seen[0], seen[-1], duration=1.5 * model.mean_duration)
        stray = np.linalg.norm(rollout[:, None] - seen[None], axis=2).min(axis=1).max()
        closest = np.linalg.norm(rollout - seen[-1], axis=1).min()
        print(f"{path.name}: path within {1000 * stray:.1f} mm of the demonstration, "
              f"closest approach to its goal {1000 * closest:.1f} mm")  # fmt: skip
    return 0


if __name__ == "__main__":
    sys.exit(main())
