"""Fit a Closed Loop Primitive to a few demonstrations and roll it out from a new start.

Five synthetic reaches (minimum-jerk progress along a line, bent by an arc that
lifts the hand 10 cm over the table, 0.9-1.3 s long, from starts scattered
around one point) are the demonstrations: plain ``(n, 3)`` position arrays
sampled at 100 Hz. ``ClosedLoopPrimitive.fit`` translates each to its own end
point and learns the forcing term with LWPR; ``rollout`` then generates the
movement from a start and to a goal that no demonstration used. The script
prints the learned length scale, how high the rollout lifts the hand (the
demonstrations' arc), its closest approach to the goal and its end error
after 2 s: the demonstrations end where their speed falls below the onset
speed, still braking, so the forcing term learned there holds a hand at rest
a few centimetres short of g until the weighting factor w_f removes it
(slowly: its time constant at rest is about 10 s). ``--plot`` draws the
demonstrations and the rollout with matplotlib (``pip install
clp-game[report]``), on screen or into the PNG file named after it.
"""

from __future__ import annotations

import argparse

import numpy as np

from clp import ClosedLoopPrimitive
from clp.synthetic import minimum_jerk

DT = 0.01
"""Sampling interval (s) of the demonstrations."""


def reach(start, goal, lift: float, duration: float, rest: float = 0.3) -> np.ndarray:
    """A reach from start to goal (m) arcing ``lift`` metres up, with rests; shape (n, 3)."""
    t = np.arange(0.0, duration + 2 * rest, DT)
    s = minimum_jerk((t - rest) / duration)[:, None]
    start, goal = np.asarray(start, dtype=float), np.asarray(goal, dtype=float)
    return start + s * (goal - start) + lift * np.sin(np.pi * s) * np.array([0.0, 0.0, 1.0])


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument(
        "--plot", nargs="?", const="", metavar="PNG", help="draw with matplotlib (into PNG)"
    )
    args = parser.parse_args()

    rng = np.random.default_rng(0)
    starts = np.array([0.45, 0.0, 0.1]) + rng.normal(0, 0.03, (5, 3))
    demos = [reach(start, [0.1, 0.2, 0.0], 0.1, rng.uniform(0.9, 1.3)) for start in starts]
    model = ClosedLoopPrimitive().fit(demos, times=DT)
    ell = model.primitive.length_scale
    print(f"fitted {len(demos)} demonstrations: length scale {ell:.3f} m, "
          f"mean duration {model.mean_duration:.2f} s")  # fmt: skip

    goal = np.array([0.2, 0.3, 0.05])
    start = goal + np.array([0.37, -0.22, 0.09])
    x = model.rollout(start, goal, duration=2.0)
    distance = np.linalg.norm(x - goal, axis=1)
    closest = int(np.argmin(distance))
    lift = x[:, 2] - np.interp(x[:, 0], [goal[0], start[0]], [goal[2], start[2]])
    seconds = (len(x) - 1) * model.dt
    print(f"rollout of {len(x)} samples ({seconds:.2f} s) from {start} to {goal}")
    print(f"largest lift above the straight line: {100 * lift.max():.1f} cm")
    print(f"closest approach to the goal: {1000 * distance[closest]:.1f} mm "
          f"at {closest * model.dt:.2f} s")  # fmt: skip
    print(f"end error: {1000 * distance[-1]:.1f} mm")

    if args.plot is not None:
        plot(demos, x, goal, args.plot)


def plot(demos: list[np.ndarray], x: np.ndarray, goal: np.ndarray, path: str) -> None:
    """Demonstrations (thin) and the rollout (thick) in the x–z plane; on screen or to PNG."""
    try:
        import matplotlib

        if path:
            matplotlib.use("Agg")
        import matplotlib.pyplot as plt
    except ImportError:
        print("matplotlib is not installed (pip install clp-game[report]): no plot")
        return
    fig, ax = plt.subplots(figsize=(6, 4))
    for i, demo in enumerate(demos):
        label = "demonstrations" if i == 0 else None
        ax.plot(demo[:, 0], demo[:, 2], color="0.6", lw=1, label=label)
    ax.plot(x[:, 0], x[:, 2], color="C0", lw=2.5, label="rollout")
    ax.plot(*goal[[0, 2]], "k*", ms=12, label="goal")
    ax.set(xlabel="x (m)", ylabel="z (m)", title="Closed Loop Primitive: a new start and goal")
    ax.legend()
    if path:
        fig.savefig(path, dpi=100)
        print(f"saved {path}")
    else:
        plt.show()


if __name__ == "__main__":
    main()
