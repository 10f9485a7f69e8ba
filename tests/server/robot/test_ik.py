"""Tests of the Pinocchio kinematics and the resolved-rate step."""

from __future__ import annotations

import mujoco
import numpy as np
import pytest

from server.robot.controller import ROBOT_FROM_SCENE
from server.robot.ik import IKConfig, Kinematics, resolved_rate
from server.robot.scene import HAND_SITES, ROBOT_JOINTS, SIDES, rest_qpos


@pytest.fixture(scope="module")
def kinematics() -> Kinematics:
    return Kinematics(ROBOT_JOINTS)


def _random_q(kinematics: Kinematics, rng: np.random.Generator) -> np.ndarray:
    return rng.uniform(kinematics.lower, kinematics.upper)


def test_pinocchio_and_mujoco_agree_on_the_hands(scene, layout, kinematics):
    """Same URDF, joints matched by name: the hand points coincide (root → scene)."""
    rng = np.random.default_rng(0)
    data = mujoco.MjData(scene)
    qadr = [scene.joint(n).qposadr[0] for n in ROBOT_JOINTS]
    for _ in range(20):
        q = _random_q(kinematics, rng)
        data.qpos[:] = rest_qpos(scene)
        data.qpos[qadr] = q
        mujoco.mj_kinematics(scene, data)
        for side in SIDES:
            expected = ROBOT_FROM_SCENE @ kinematics.hand_position(q, side) + layout.root_position
            np.testing.assert_allclose(data.site(HAND_SITES[side]).xpos, expected, atol=1e-9)


def test_joint_limits_match_mujoco(scene, kinematics):
    for i, name in enumerate(ROBOT_JOINTS):
        np.testing.assert_allclose(
            scene.joint(name).range, [kinematics.lower[i], kinematics.upper[i]]
        )


def test_unknown_joint_names_are_rejected():
    with pytest.raises(ValueError, match="joint names do not match"):
        Kinematics(ROBOT_JOINTS[:-1])


@pytest.mark.parametrize("side", SIDES)
def test_jacobian_matches_finite_differences(kinematics, side):
    rng = np.random.default_rng(1)
    q = _random_q(kinematics, rng)
    position, jac = kinematics.hand_jacobian(q, side)
    np.testing.assert_allclose(position, kinematics.hand_position(q, side))
    chain = kinematics.chain[side]
    h = 1e-6
    numeric = np.empty_like(jac)
    for k, j in enumerate(chain):
        dq = np.zeros_like(q)
        dq[j] = h
        numeric[:, k] = (
            kinematics.hand_position(q + dq, side) - kinematics.hand_position(q - dq, side)
        ) / (2 * h)
    np.testing.assert_allclose(jac, numeric, atol=1e-7)


def _chain_args(kinematics, side, q):
    chain = kinematics.chain[side]
    weights = np.where(np.arange(10) < 3, 0.3, 1.0)
    return chain, kinematics.lower[chain], kinematics.upper[chain], weights


def test_resolved_rate_tracks_the_velocity_away_from_limits(kinematics):
    rng = np.random.default_rng(2)
    config = IKConfig(posture_gain=0.0, damping=1e-4)
    mid = 0.5 * (kinematics.lower + kinematics.upper)
    for side in SIDES:
        chain, lo, hi, w = _chain_args(kinematics, side, mid)
        _, jac = kinematics.hand_jacobian(mid, side)
        v = rng.normal(0.0, 0.05, 3)
        qdot = resolved_rate(jac, v, mid[chain], mid[chain], lo, hi, w, config, 0.01)
        np.testing.assert_allclose(jac @ qdot, v, atol=1e-6)


def test_posture_term_stays_in_the_null_space(kinematics):
    rng = np.random.default_rng(3)
    q = 0.5 * (kinematics.lower + kinematics.upper)
    chain, lo, hi, w = _chain_args(kinematics, "right", q)
    _, jac = kinematics.hand_jacobian(q, "right")
    rest = q[chain] + rng.normal(0.0, 0.1, chain.size)
    config = IKConfig(posture_gain=1.0, damping=1e-4)
    qdot = resolved_rate(jac, np.zeros(3), q[chain], rest, lo, hi, w, config, 0.01)
    assert np.linalg.norm(qdot) > 1e-3  # it moves towards the rest posture…
    np.testing.assert_allclose(jac @ qdot, 0.0, atol=1e-6)  # …without moving the hand


def test_resolved_rate_respects_position_and_speed_limits(kinematics):
    rng = np.random.default_rng(4)
    config = IKConfig()
    dt = 0.01
    for _ in range(200):
        side = SIDES[rng.integers(2)]
        q = _random_q(kinematics, rng)
        chain, lo, hi, w = _chain_args(kinematics, side, q)
        qc = np.clip(q[chain], lo + config.limit_margin, hi - config.limit_margin)
        _, jac = kinematics.hand_jacobian(q, side)
        v = rng.normal(0.0, 1.0, 3)  # fast: often needs clamping and scaling
        qdot = resolved_rate(jac, v, qc, qc, lo, hi, w, config, dt)
        assert np.isfinite(qdot).all()
        assert np.abs(qdot).max() <= config.max_joint_speed + 1e-12
        q_next = qc + qdot * dt
        assert (q_next >= lo + config.limit_margin - 1e-12).all()
        assert (q_next <= hi - config.limit_margin + 1e-12).all()


def test_clamped_joint_hands_its_share_to_the_others(kinematics):
    q = 0.5 * (kinematics.lower + kinematics.upper)
    chain, lo, hi, w = _chain_args(kinematics, "right", q)
    _, jac = kinematics.hand_jacobian(q, "right")
    config = IKConfig(posture_gain=0.0, damping=1e-4, limit_margin=0.0)
    v = 0.05 * jac[:, 4] / np.linalg.norm(jac[:, 4])
    free = resolved_rate(jac, v, q[chain], q[chain], lo, hi, w, config, 0.01)
    # Put the joint that helps most against the limit it would move towards.
    k = int(np.argmax(np.abs(free)))
    qc = q[chain].copy()
    qc[k] = hi[k] if free[k] > 0 else lo[k]
    qdot = resolved_rate(jac, v, qc, qc, lo, hi, w, config, 0.01)
    assert qdot[k] == 0.0
    np.testing.assert_allclose(jac @ qdot, v, atol=1e-5)


@pytest.mark.parametrize(
    ("kwargs", "message"),
    [
        ({"damping": 0.0}, "damping must be > 0, got 0.0"),
        ({"max_joint_speed": -1.0}, "max_joint_speed must be > 0, got -1.0"),
        ({"limit_margin": -0.1}, "limit_margin must be >= 0, got -0.1"),
        ({"posture_gain": -1.0}, "posture_gain must be >= 0, got -1.0"),
        ({"torso_weight": 0.0}, "torso_weight must be in (0, 1], got 0.0"),
    ],
)
def test_ik_config_rejects_bad_values(kwargs, message):
    with pytest.raises(ValueError) as excinfo:
        IKConfig(**kwargs)
    assert str(excinfo.value) == message
