"""Recognize which action, on which object, a hand is performing while it moves.

Two actions are demonstrated on two objects on a table, a cup and a box: ``over``
reaches the object lifting the hand 12 cm over the table, ``around`` reaches it
swinging 12 cm wide; each ends 5 cm in front of its object. ``fit_actions``
learns one primitive per action (with a shared length scale) and the goal
offset relative to the objects; ``Recognizer`` simulates every action × object
hypothesis from the moment the observed hand starts moving and compares the
simulations with what it sees. A new reach (``around`` the box, slower than
any demonstration) is fed sample by sample, as a tracker would deliver it; the
script prints the recognition signals rs (eq. 12 of the paper) every 50 ms
from the onset and the decision, taken once rs_top1 / rs_top2 exceeds Υ.
"""

from __future__ import annotations

import numpy as np

from clp import Recognizer, fit_actions
from clp.synthetic import minimum_jerk

DT = 0.01
"""Sampling interval (s) of the tracker."""
OBJECTS = {"cup": np.array([0.1, 0.2, 0.0]), "box": np.array([0.1, -0.2, 0.0])}
"""Object positions (m) on the table."""
SWINGS = {"over": np.array([0.0, 0.0, 0.12]), "around": np.array([0.12, 0.0, 0.0])}
"""Each action's bulge (m) at mid-reach."""
APPROACH = np.array([0.05, 0.0, 0.0])
"""Where the hand ends relative to the object (m)."""


def reach(start, goal, swing, duration: float, rest: float = 0.3) -> tuple[np.ndarray, np.ndarray]:
    """(t, x) of a minimum-jerk reach bent by ``swing`` (m), with rests; x shape (n, 3)."""
    t = np.arange(0.0, duration + 2 * rest, DT)
    s = minimum_jerk((t - rest) / duration)[:, None]
    return t, start + s * (goal - start) + np.sin(np.pi * s) * swing


def demonstrations(rng: np.random.Generator) -> tuple[dict, dict]:
    """Six demonstrations per action (alternating objects) and each one's object position."""
    demos: dict[str, list[np.ndarray]] = {}
    objects: dict[str, list[np.ndarray]] = {}
    for action, swing in SWINGS.items():
        for i in range(6):
            where = OBJECTS["cup" if i % 2 else "box"]
            start = np.array([0.45, 0.0, 0.1]) + rng.normal(0, 0.03, 3)
            goal = where + APPROACH + rng.normal(0, 0.005, 3)
            _, x = reach(start, goal, swing, rng.uniform(0.9, 1.2))
            demos.setdefault(action, []).append(x + rng.normal(0, 0.0005, x.shape))
            objects.setdefault(action, []).append(where)
    return demos, objects


def main() -> None:
    rng = np.random.default_rng(0)
    demos, objects = demonstrations(rng)
    primitives = fit_actions(demos, times=DT, objects=objects)
    for name, model in primitives.items():
        print(f"{name}: goal offset {np.round(model.goal_offset, 3)} m")
    recognizer = Recognizer(primitives, OBJECTS)
    print(f"hypotheses: {', '.join(recognizer.labels)}; Υ = {recognizer.config.threshold}")

    t, x = reach(np.array([0.47, 0.02, 0.12]), OBJECTS["box"] + APPROACH, SWINGS["around"], 1.4)
    print("   t (s)  " + "  ".join(f"{label:>12}" for label in recognizer.labels))
    for k, (tk, xk) in enumerate(zip(t, x, strict=True)):
        step = recognizer.feed(tk, xk)
        shown = step.decision is None or tk <= step.decision.t + 0.1
        if step.started and k % 5 == 0 and shown:
            print(f"  {tk:5.2f}   " + "  ".join(f"{rs:12.3f}" for rs in step.signals))
    decision = recognizer.decision
    if decision is None:
        print("no decision")
    else:
        print(f"decision: {decision.label} at t = {decision.t:.2f} s "
              f"({decision.t - 0.3:.2f} s after the hand started moving)")  # fmt: skip


if __name__ == "__main__":
    main()
