"""The robot driven by a learned ``clp.learning.ModelSet`` (a small synthetic training)."""

from __future__ import annotations

import numpy as np
import pytest

from server.robot.robot import Robot

learning = pytest.importorskip("clp.learning")
synthetic = pytest.importorskip("clp.synthetic")


@pytest.fixture(scope="module")
def model_set():
    dataset = synthetic.generate_dataset(
        synthetic.ProtocolConfig(grid_points=2, test_per_pair=0), seed=0
    )
    config = learning.TrainingConfig(max_epochs=15, patience=3)
    return learning.train_model_set(dataset, config, seed=0, workers=1)


@pytest.mark.parametrize(("action", "obj"), [("T", "LO"), ("L", "RO")])
def test_learned_counter_action_reaches_its_goal(model_set, scene, layout, action, obj):
    robot = Robot(models=model_set, layout=layout, model=scene)
    assert robot.decide(action, obj)
    # The learned goal offset, turned into the scene, opposes the actor's.
    actor_side = model_set.goal_offset(action)
    robot_side = robot.goal - layout.object_position(obj)
    assert actor_side @ robot_side < -0.5 * np.linalg.norm(actor_side) ** 2
    best = np.inf
    for _ in range(400):
        robot.step()
        assert np.isfinite(robot.data.qpos).all()
        q = robot.joint_positions
        assert ((q >= robot.lower - 1e-3) & (q <= robot.upper + 1e-3)).all()
        best = min(best, float(np.linalg.norm(robot.hand_position(robot.acting_side) - robot.goal)))
    assert best < 0.03
    assert np.linalg.norm(robot.hand_position(robot.acting_side) - robot.goal) < 0.03
    assert robot.max_table_penetration <= 0.005
