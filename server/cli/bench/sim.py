"""``clp bench sim``: speed of the simulated iCub (MuJoCo + Pinocchio IK + CLP control).

Runs the eight counter actions back to back — decide, act for ``--act`` s, the
actor leaves, return to rest — and times every 10-ms control tick (CLP, IK,
commands and the five 2-ms physics steps). The real-time factor is simulated
time over wall time; it is reported as the median over ``--repeats`` runs,
with the same ratio over the process's CPU time (insensitive to other
processes taking the cores) and the load average at the start.
"""

from __future__ import annotations

import argparse
import json
import os
import sys
import time

import numpy as np

_ACTIONS = ("L", "R", "T", "B")
_OBJECTS = ("LO", "RO")


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--json", action="store_true", help="print one JSON object")
    parser.add_argument(
        "--seconds", type=float, default=20.0, help="simulated seconds per repeat (default 20)"
    )
    parser.add_argument("--repeats", type=int, default=3, help="runs; the median is reported")
    parser.add_argument(
        "--act", type=float, default=1.5, help="seconds of acting before the actor leaves"
    )
    parser.add_argument(
        "--models",
        metavar="MODEL_DIR",
        help="a learned model set (clp train); default: spring counter actions (f = 0)",
    )


def _run_once(robot, seconds: float, act: float) -> tuple[np.ndarray, float, float]:
    """Tick durations (ns), wall time and process CPU time (s) of one run from rest."""
    robot.reset()
    n_ticks = round(seconds / robot.config.dt)
    act_ticks = round(act / robot.config.dt)
    durations = np.empty(n_ticks, dtype=np.int64)
    cycle = [(a, o) for o in _OBJECTS for a in _ACTIONS]
    k, since = 0, 0
    clock = time.perf_counter_ns
    cpu_start = time.process_time()
    start = clock()
    for i in range(n_ticks):
        t0 = clock()
        if robot.phase == "rest":
            robot.decide(*cycle[k % len(cycle)])
            k += 1
            since = 0
        elif robot.phase == "acting":
            since += 1
            if since >= act_ticks:
                robot.actor_left()
        robot.step()
        durations[i] = clock() - t0
    return durations, (clock() - start) * 1e-9, time.process_time() - cpu_start


def measure(robot, seconds: float, repeats: int, act: float) -> dict:
    """Time ``repeats`` runs of ``seconds`` simulated seconds each; a JSON-ready summary."""
    _run_once(robot, 1.0, act)  # warm-up: caches, allocations
    factors, cpu_factors, ticks = [], [], []
    load = os.getloadavg()[0]
    for _ in range(repeats):
        durations, wall, cpu = _run_once(robot, seconds, act)
        factors.append(seconds / wall)
        cpu_factors.append(seconds / cpu)
        ticks.append(durations)
    all_ticks = np.concatenate(ticks) * 1e-3
    return {
        "real_time_factor": float(np.median(factors)),
        "real_time_factor_runs": [round(f, 2) for f in factors],
        "cpu_time_factor": float(np.median(cpu_factors)),
        "load_average_1min": round(load, 2),
        "tick_median_us": float(np.median(all_ticks)),
        "tick_p99_us": float(np.percentile(all_ticks, 99)),
        "ticks": int(all_ticks.size),
        "control_period_s": robot.config.dt,
        "physics_timestep_s": float(robot.model.opt.timestep),
        "substeps": robot.config.substeps,
        "simulated_seconds_per_run": seconds,
    }


def run(args: argparse.Namespace) -> int:
    from server.robot.robot import Robot

    if not args.seconds > 0 or args.repeats < 1 or not args.act > 0:
        raise ValueError("--seconds and --act must be > 0 and --repeats >= 1")
    models = None
    if args.models:
        from clp.model_io import load_model_set

        models = load_model_set(args.models)
    robot = Robot(models=models)
    result = measure(robot, args.seconds, args.repeats, args.act)
    result["models"] = args.models or "spring (f = 0)"
    if args.json:
        sys.stdout.write(json.dumps(result) + "\n")
    else:
        runs = ", ".join(f"{f:.1f}" for f in result["real_time_factor_runs"])
        sys.stdout.write(
            f"real-time factor {result['real_time_factor']:.1f} (runs {runs}; "
            f"CPU-time factor {result['cpu_time_factor']:.1f}, "
            f"load average {result['load_average_1min']:.2f}); "
            f"tick median {result['tick_median_us']:.0f} µs, p99 {result['tick_p99_us']:.0f} µs "
            f"over {result['ticks']} ticks of {robot.config.dt * 1e3:.0f} ms "
            f"({robot.config.substeps} × {robot.model.opt.timestep * 1e3:.0f}-ms physics)\n"
        )
    return 0
