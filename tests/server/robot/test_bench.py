"""Tests of ``clp bench sim`` (its figures are measured by the benchmark, not here)."""

from __future__ import annotations

import argparse

import pytest

from server.cli.bench import sim
from server.robot.robot import Robot


def test_measure_reports_the_real_time_factor_over_every_counter_action(scene, layout):
    robot = Robot(layout=layout, model=scene)
    decisions = []
    decide = robot.decide

    def record(action, obj):
        decisions.append((action, obj))
        return decide(action, obj)

    robot.decide = record
    result = sim.measure(robot, seconds=18.0, repeats=1, act=0.5)
    assert result["real_time_factor"] > 0
    assert result["ticks"] == 1800
    assert 0 < result["tick_median_us"] <= result["tick_p99_us"]
    assert {(a, o) for a in "LRTB" for o in ("LO", "RO")} <= set(decisions)


def test_bench_sim_rejects_bad_arguments():
    parser = argparse.ArgumentParser()
    sim.add_arguments(parser)
    with pytest.raises(ValueError, match="--seconds and --act must be > 0"):
        sim.run(parser.parse_args(["--seconds", "0"]))
