"""Limits as bounds on qdd, and the controller respecting them at full speed."""

import numpy as np
import pytest

from control_scenarios import make_plant
from scp_wbc.control import ControllerConfig, Reference, RobotState, WholeBodyController
from scp_wbc.control.limits import JointPositionLimit, JointTorqueLimit, JointVelocityLimit


def test_viability_bound_brakes_before_the_limit(robot):
    """Pushing at the position limit's upper bound from full speed never crosses q_max - margin
    and never needs more deceleration than brake_fraction * a_max (plus one tick's worth)."""
    state = RobotState(robot)
    dt, margin, frac = 1e-3, 0.05, 0.5
    lim = JointPositionLimit(robot.q_min, robot.q_max, robot.a_max, margin, frac)
    q = robot.q_home.copy()
    q[:] = np.clip(q, robot.q_min + 0.2, robot.q_max - 0.6)
    dq = robot.v_max.copy()
    min_acc = np.zeros(robot.n)
    for _ in range(3000):
        state.q, state.dq = q, dq
        qdd = np.minimum(lim.compute_bounds(state, dt).upper, 1e3)
        min_acc = np.minimum(min_acc, qdd)
        dq = dq + dt * qdd
        q = q + dt * dq
        assert np.all(q <= robot.q_max - margin + 1e-9)
    assert np.all(min_acc >= -frac * robot.a_max * 1.05 - 1.0)
    assert np.all(np.abs(dq) < 0.05)  # came to rest at the limit


def test_limits_as_inequalities(robot):
    state = RobotState(robot)
    rng = np.random.default_rng(0)
    state.update(robot.random_configuration(rng), rng.uniform(-1, 1, robot.n))
    bias = rng.uniform(-1, 1, robot.n)
    for lim in (JointPositionLimit(robot.q_min, robot.q_max, robot.a_max), JointVelocityLimit(robot.v_max),
                JointTorqueLimit(robot.tau_max)):
        b = lim.compute_bounds(state, 1e-3, bias)
        G, h = lim.compute_qp_inequalities(state, 1e-3, bias)
        assert G.shape == (2 * robot.n, robot.n) and h.shape == (2 * robot.n,)
        for _ in range(20):
            x = rng.uniform(-200, 200, robot.n)
            v = x if b.C is None else b.C @ x
            inside = bool(np.all(v <= b.upper) and np.all(v >= b.lower))
            assert inside == bool(np.all(G @ x <= h))
    tl = JointTorqueLimit(robot.tau_max, margin=0.1)
    b = tl.compute_bounds(state, 1e-3, bias)
    qdd = np.linalg.solve(state.M, b.upper)
    assert np.allclose(state.M @ qdd + state.h + bias, 0.9 * robot.tau_max)


def _track(robot, plant, worst, tau):
    worst["tau"] = max(worst["tau"], float(np.max(np.abs(tau) / robot.tau_max)))
    worst["q"] = max(worst["q"], float(np.max(np.maximum(plant.q - robot.q_max, robot.q_min - plant.q))))
    worst["dq"] = max(worst["dq"], float(np.max(np.abs(plant.dq) / robot.v_max)))
    worst["collisions"] += plant.contact().non_tool_contact


# far outside the workspace and clear of the task surface (the test is about limits, not collisions)
FAR_TARGETS = [np.array([2.0, 1.5, 1.5]), np.array([-1.5, -2.0, 0.5]), np.array([-1.0, 1.0, 2.5]),
               np.array([0.0, -2.0, 2.0])]


@pytest.mark.parametrize("robot_name", ["iiwa14", "panda"])
def test_far_targets_respect_all_limits_in_plant(robot_name):
    """10 s in the MuJoCo plant chasing targets far outside the workspace: in every tick q, dq and
    tau stay inside their limits."""
    robot, task, plant = make_plant(robot_name, "whiteboard")
    plant.reset(robot.q_home)
    controller = WholeBodyController(robot, ControllerConfig(), dt=plant.dt)
    controller.reset(robot.q_home)
    T0 = robot.frame_pose(robot.q_home)
    worst = dict(q=-np.inf, dq=0.0, tau=0.0, collisions=0)
    per_target = 10000 // len(FAR_TARGETS)
    for k in range(10000):
        ref = T0.copy()
        ref[:3, 3] = FAR_TARGETS[k // per_target]
        tau, status = controller.update(plant.q, plant.dq, plant.measured_torque(), Reference(pose=ref))
        assert not status.fallback and np.all(np.isfinite(tau))
        plant.step(tau)
        _track(robot, plant, worst, tau)
    assert worst["collisions"] == 0
    assert worst["q"] <= 0.0 and worst["dq"] <= 1.0 and worst["tau"] <= 1.0, worst
    assert worst["dq"] > 0.9  # it did run at full speed


@pytest.mark.parametrize("robot_name", ["iiwa14", "panda"])
def test_posture_beyond_joint_limits_respects_all_limits_in_plant(robot_name):
    """Posture targets beyond every joint limit with a high gain (5 s each way): the joints run
    into the limits (or the robot file's working range) at full speed and stop inside them."""
    robot, task, plant = make_plant(robot_name, "whiteboard")
    plant.reset(robot.q_home)
    cfg = ControllerConfig()
    cfg.frame.active = False
    cfg.posture.weight, cfg.posture.kp = 1.0, 400.0
    controller = WholeBodyController(robot, cfg, dt=plant.dt)
    controller.reset(robot.q_home)
    worst = dict(q=-np.inf, dq=0.0, tau=0.0, collisions=0)
    for sign in (1.0, -1.0):
        controller.posture_task.q_ref = robot.q_max + 1.0 if sign > 0 else robot.q_min - 1.0
        for _ in range(5000):
            tau, status = controller.update(plant.q, plant.dq, plant.measured_torque(), Reference(pose=np.eye(4)))
            assert not status.fallback
            plant.step(tau)
            _track(robot, plant, worst, tau)
        # every joint ended at its limit, inside the margin (the iiwa's elbow at its working range)
        gap = robot.work_max - plant.q if sign > 0 else plant.q - robot.work_min
        assert np.all(gap < 0.1) and np.all(gap > 0.0)
        assert "position" in " ".join(status.active_limits)
    assert worst["q"] <= 0.0 and worst["dq"] <= 1.0 and worst["tau"] <= 1.0, worst
    assert worst["dq"] > 0.9


@pytest.mark.parametrize("kind", ["position", "velocity"])
def test_a_disturbance_tightens_only_the_side_it_drives_towards(robot, kind):
    """A disturbance towards a joint's upper limit (position) or its +v limit (velocity) lowers
    the upper bound by as much and leaves the lower one; the other way the mirror; None restores
    the plain bounds."""
    state = RobotState(robot)
    if kind == "position":
        state.update(0.5 * (robot.q_min + robot.q_max), 0.3 * robot.v_max)
        lim, size = JointPositionLimit(robot.q_min, robot.q_max, robot.a_max), 7.0
    else:
        state.update(robot.q_home, 0.5 * robot.v_max)
        lim, size = JointVelocityLimit(robot.v_max), 9.0
    plain = lim.compute_bounds(state, 1e-3)
    a = np.where(np.arange(robot.n) % 2 == 0, size, -size)
    lim.set_disturbance(a)
    pushed = lim.compute_bounds(state, 1e-3)
    up = a > 0
    assert np.allclose(pushed.upper[up], plain.upper[up] - size) and np.array_equal(pushed.lower[up], plain.lower[up])
    assert np.allclose(pushed.lower[~up], plain.lower[~up] + size) and np.array_equal(pushed.upper[~up], plain.upper[~up])
    lim.set_disturbance(None)
    restored = lim.compute_bounds(state, 1e-3)
    assert np.array_equal(restored.upper, plain.upper) and np.array_equal(restored.lower, plain.lower)


@pytest.mark.parametrize("external_torque", [False, True])
@pytest.mark.parametrize("sign", [1.0, -1.0])
def test_a_push_towards_a_limit_is_braked_against(external_torque, sign):
    """The iiwa14's wrist (joint 5, 0.04 kg m^2) runs at full speed towards a limit and, from 0.5
    rad before it, is pushed on by 2 N m (47 rad/s^2, four times its a_max). Counting the
    observer's external torque, the controller stops it at the margin; without, the push carries
    it through the limit (so the test can fail)."""
    from control_pin_plant import PinPlant
    from scp_wbc.robot import load_robot

    robot = load_robot("iiwa14")
    plant = PinPlant(robot)
    plant.reset(robot.q_home)
    cfg = ControllerConfig()
    cfg.frame.active = False
    cfg.posture.weight, cfg.posture.kp = 1.0, 400.0
    cfg.limits.external_torque = external_torque
    controller = WholeBodyController(robot, cfg, dt=plant.dt)
    controller.reset(robot.q_home)
    j, margin = 4, cfg.limits.position_margin
    limit = robot.q_max[j] if sign > 0 else robot.q_min[j]
    q_ref = robot.q_home.copy()
    q_ref[j] = limit + sign
    controller.posture_task.q_ref = q_ref
    beyond, tau_ratio = -np.inf, 0.0
    for _ in range(3000):
        tau, status = controller.update(plant.q, plant.dq, plant.applied_torque, Reference(pose=np.eye(4)))
        assert not status.fallback
        push = np.zeros(robot.n)
        if sign * (limit - plant.q[j]) < 0.5 + margin:
            push[j] = 2.0 * sign
        plant.step(tau, push)
        beyond = max(beyond, sign * (plant.q[j] - limit))  # rad past the limit (negative: inside)
        tau_ratio = max(tau_ratio, float(np.max(np.abs(tau) / robot.tau_max)))
    if external_torque:
        assert beyond <= -margin + 1e-3, beyond
        assert abs(plant.dq[j]) < 0.05  # at rest against the push
        assert tau_ratio <= 1.0
    else:
        assert beyond > 0.1, beyond


def test_counting_the_external_torque_changes_nothing_away_from_the_limits():
    """Tracking a tool reference around the iiwa14's home pose while pushed (3 N m on every joint
    from 0.5 s): with and without ``limits.external_torque`` the torques agree bit for bit, as no
    joint comes near a limit."""
    from control_pin_plant import PinPlant
    from scp_wbc.robot import load_robot

    robot = load_robot("iiwa14")
    runs = []
    for external_torque in (False, True):
        plant = PinPlant(robot)
        plant.reset(robot.q_home)
        cfg = ControllerConfig()
        cfg.limits.external_torque = external_torque
        controller = WholeBodyController(robot, cfg, dt=plant.dt)
        controller.reset(robot.q_home)
        T0 = robot.frame_pose(robot.q_home)
        taus = []
        for k in range(1500):
            ref = T0.copy()
            ref[:3, 3] += 0.1 * np.array([np.sin(2e-3 * k), np.cos(2e-3 * k) - 1.0, 0.0])
            tau, status = controller.update(plant.q, plant.dq, plant.applied_torque, Reference(pose=ref))
            assert not status.fallback
            taus.append(tau)
            plant.step(tau, np.full(robot.n, 3.0) if k >= 500 else None)
        gap = np.minimum(robot.work_max - plant.q, plant.q - robot.work_min)
        assert gap.min() > 0.3
        # the observer saw the push, so the option had a disturbance to count
        assert np.allclose(controller.estimator.external_torque, 3.0, atol=0.3)
        runs.append(np.array(taus))
    assert np.array_equal(runs[0], runs[1])


@pytest.mark.parametrize("counted", [False, True])
def test_a_push_along_the_motion_cannot_speed_a_joint_past_its_velocity_limit(counted):
    """The iiwa14's wrist (joint 5, v_max 2.27 rad/s) is driven at its velocity limit (95 % of
    v_max) and pushed on along its motion by a torque that rises to 6 N m over 20 ms (about
    150 rad/s^2 on its 0.04 kg m^2). Counting the observer's external torque in the velocity
    limit, its speed stays within the hardware's v_max and settles at the limit's 95 %; without,
    each tick's push carries it past v_max (so the test can fail). The position limit counts the
    torque in both runs."""
    from control_pin_plant import PinPlant
    from scp_wbc.robot import load_robot

    robot = load_robot("iiwa14")
    plant = PinPlant(robot)
    j = 4
    q0 = robot.q_home.copy()
    q0[j] = robot.work_min[j] + 0.3
    plant.reset(q0)
    cfg = ControllerConfig()
    cfg.frame.active = False
    cfg.posture.weight, cfg.posture.kp = 1.0, 400.0
    cfg.limits.velocity_external_torque = counted
    controller = WholeBodyController(robot, cfg, dt=plant.dt)
    controller.reset(q0)
    q_ref = q0.copy()
    q_ref[j] = robot.work_max[j] + 1.0
    controller.posture_task.q_ref = q_ref
    v_lim = (1.0 - cfg.limits.velocity_margin) * robot.v_max[j]
    pushed, speeds = False, []
    for _ in range(1200):
        tau, status = controller.update(plant.q, plant.dq, plant.applied_torque, Reference(pose=np.eye(4)))
        assert not status.fallback
        pushed = pushed or plant.dq[j] > 0.99 * v_lim
        push = np.zeros(robot.n)
        if pushed:
            push[j] = 6.0 * min(1.0, (len(speeds) + 1) / 20.0)
        plant.step(tau, push)
        if pushed:
            speeds.append(plant.dq[j])
    assert plant.q[j] < robot.work_max[j] - 1.0  # the position limit never braked
    speeds = np.array(speeds)
    assert len(speeds) > 300
    if counted:
        assert speeds.max() <= robot.v_max[j], speeds.max()
        assert abs(speeds[-100:].max() - v_lim) <= 0.005 * v_lim, speeds[-100:].max()
    else:
        assert speeds[-100:].min() > robot.v_max[j], speeds[-100:].min()
