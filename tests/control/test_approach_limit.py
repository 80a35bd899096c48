"""SurfaceApproachLimit: the tool comes down fast far from the surface, touches at ``touch_speed``,
stops pressing at ``force_limit``, does not hold a pressing tool below its force reference, and
nothing changes while the bound holds."""

import numpy as np
import pinocchio as pin
import pytest

from scp_wbc.config import ConfigError, from_dict
from scp_wbc.control import ContactFrame, ControllerConfig, Reference, WholeBodyController
from scp_wbc.control.limits import SurfaceApproachLimit
from scp_wbc.control.qp import QPResult

from control_pin_plant import PinPlant


def test_allowed_speed_falls_with_height_and_force():
    lim = SurfaceApproachLimit(touch_speed=0.05, approach_decel=1.5, force_limit=30.0)
    assert lim.allowed_speed(0.0, 0.0) == pytest.approx(0.05)
    assert lim.allowed_speed(0.02, 0.0) == pytest.approx(np.sqrt(0.05 ** 2 + 2 * 1.5 * 0.02))  # 0.25 m/s
    assert lim.allowed_speed(-0.004, 0.0) == pytest.approx(0.05)  # below the plane: the touch speed
    assert lim.allowed_speed(-0.004, 15.0) == pytest.approx(0.025)
    assert lim.allowed_speed(-0.004, 30.0) == pytest.approx(0.0)
    assert lim.allowed_speed(-0.004, 45.0) < 0.0  # over the limit the tool has to back off
    assert lim.allowed_speed(0.0, -5.0) == pytest.approx(0.05)  # a negative estimate is no pull


def test_row_is_the_normal_acceleration_plus_the_unseen_forces(robot):
    """``C qdd`` + drift + lam (f - f_cmd) is n . (tool acceleration) under forward dynamics with
    the force task's torque and the contact force both applied; with the external joint torque
    given, under any external wrench."""
    from scp_wbc.control import RobotState

    q = robot.q_home + np.linspace(-0.1, 0.1, robot.n)
    dq = np.linspace(0.3, -0.2, robot.n)
    state = RobotState(robot)
    state.update(q, dq)
    n = np.array([0.1, -0.2, 1.0]) / np.linalg.norm([0.1, -0.2, 1.0])
    f, f_cmd = 7.0, 12.0
    lim = SurfaceApproachLimit(contact_force=None)  # the whole prediction, however hard it presses
    lim.set_contact(state.p - 0.01 * n, n, f, f_cmd)
    b = lim.compute_bounds(state, 1e-3)
    qdd = np.linspace(-1.0, 2.0, robot.n)
    # the QP's torque for qdd, plus the force task's, plus the contact force; ABA gives what happens
    Jv = state.J[:3]
    tau = state.M @ qdd + state.h - Jv.T @ n * f_cmd
    model, data = robot.model, robot.model.createData()
    qdd_real = pin.aba(model, data, q, dq, tau + Jv.T @ n * f)
    a_n_real = float(n @ (Jv @ qdd_real + state.dJdq[:3]))
    # the row's own prediction: C qdd + (everything the lower bound moved to the other side)
    s = lim.allowed_speed(lim.height(state), f)
    v_n = float(n @ Jv @ dq)
    ds = lim.approach_decel * v_n / np.sqrt(lim.touch_speed ** 2 + 2 * lim.approach_decel * 0.01)  # 1 cm above
    shift = -(s + v_n) / lim.brake_time - ds - b.lower[0]  # = n . dJdq + lam (f - f_cmd)
    assert float(b.C[0] @ qdd) + shift == pytest.approx(a_n_real, rel=1e-6, abs=1e-6)
    assert lim.height(state) == pytest.approx(0.01)
    # with the observer's external torque: a contact wrench with friction and a moment, which the
    # normal force alone does not describe
    wrench = np.array([3.0, -2.0, 0.0, 0.1, 0.0, -0.2]) + np.concatenate([n * f, np.zeros(3)])
    tau_ext = state.J.T @ wrench
    lim.set_contact(state.p - 0.01 * n, n, f, f_cmd, external_torque=tau_ext)
    b2 = lim.compute_bounds(state, 1e-3)
    qdd_real = pin.aba(model, data, q, dq, tau + tau_ext)
    a_n_real = float(n @ (Jv @ qdd_real + state.dJdq[:3]))
    shift = -(s + v_n) / lim.brake_time - ds - b2.lower[0]
    assert float(b2.C[0] @ qdd) + shift == pytest.approx(a_n_real, rel=1e-6, abs=1e-6)
    assert abs(b2.lower[0] - b.lower[0]) > 0.01  # the friction and moment matter here
    # pressing (f >= contact_force), the command's excess over the force is no longer counted:
    # only the damper is left; a surface pushing back harder than commanded still counts
    pressing = SurfaceApproachLimit(contact_force=3.0)
    pressing.set_contact(state.p - 0.01 * n, n, f, f_cmd)
    damper = -(s + v_n) / lim.brake_time - ds - float(n @ state.dJdq[:3])
    assert pressing.compute_bounds(state, 1e-3).lower[0] == pytest.approx(damper)
    pressing.set_contact(state.p - 0.01 * n, n, f_cmd, f)  # 12 N measured, 7 N commanded
    lim.set_contact(state.p - 0.01 * n, n, f_cmd, f)
    assert pressing.compute_bounds(state, 1e-3).lower[0] == pytest.approx(lim.compute_bounds(state, 1e-3).lower[0])
    assert pressing.compute_bounds(state, 1e-3).lower[0] < damper - 0.1
    assert pressing.unseen_weight(0.0) == 1.0 and pressing.unseen_weight(1.5) == pytest.approx(0.5)
    assert pressing.unseen_weight(f) == 0.0 and lim.unseen_weight(f) == 1.0


def _dive(robot, limit_on: bool, force_on: bool = False, height: float = 0.06, depth: float = 0.04,
          spring: float = 0.0, ticks: int = 1200):
    """Drive the tool at a target ``depth`` m beyond a plane ``height`` m below it (along the tool's
    z). Returns the tool's height above the plane (m), normal velocity (m/s), the spring force (N)
    per tick and the controller."""
    cfg = ControllerConfig()
    cfg.approach_limit.active = limit_on
    ctrl = WholeBodyController(robot, cfg)
    plant = PinPlant(robot)
    q0 = robot.q_home.copy()
    plant.reset(q0)
    ctrl.reset(q0)
    T0 = robot.frame_pose(q0)
    n = -T0[:3, 2]  # the surface faces the tool
    p_c = T0[:3, 3] - height * n
    target = T0.copy()
    target[:3, 3] = p_c - depth * n
    contact = ContactFrame(point=p_c, normal=n, active=force_on)
    d, vn, force, statuses = [], [], [], []
    tau_meas = None
    for _ in range(ticks):
        tau, st = ctrl.update(plant.q, plant.dq, tau_meas, Reference(pose=target), contact)
        statuses.append(st)
        h = float(n @ (ctrl.state.p - p_c))
        f = spring * max(0.0, -h)
        d.append(h)
        vn.append(float(n @ ctrl.state.twist[:3]))
        force.append(f)
        ext = ctrl.state.J[:3].T @ n * f
        plant.step(tau, external=ext)
        tau_meas = plant.applied_torque
    return np.array(d), np.array(vn), np.array(force), ctrl, statuses


def _crossing_speed(d, vn):
    k = int(np.flatnonzero(d <= 0.0)[0])
    return -vn[k]


def test_a_dive_touches_down_at_the_touch_speed(robot):
    d_off, vn_off, _, _, _ = _dive(robot, limit_on=False)
    d_on, vn_on, _, ctrl, sts = _dive(robot, limit_on=True)
    lim = ctrl.approach_limit
    assert _crossing_speed(d_off, vn_off) > 3.0 * lim.touch_speed  # the frame task alone dives
    assert _crossing_speed(d_on, vn_on) < 1.1 * lim.touch_speed
    allowed = np.array([lim.allowed_speed(h, 0.0) for h in d_on])
    assert np.all(vn_on >= -allowed - 0.005)  # the bound holds all the way down
    assert any("approach" in st.active_limits for st in sts)
    assert not any(st.fallback for st in sts)
    assert d_on.min() < -0.01  # it still goes where it is sent (no surface in this plant)


def test_force_feed_forward_before_touching_is_counted(robot):
    """With force control on above the surface, the force task's push (its torque is added beside
    the QP) would accelerate the tool into it; the limit's force term holds it to the touch speed."""
    d, vn, _, ctrl, sts = _dive(robot, limit_on=True, force_on=True, height=0.008, depth=0.0, ticks=800)
    assert sts[10].force_command == pytest.approx(10.0)  # the feed-forward is on from the start
    assert _crossing_speed(d, vn) < 1.1 * ctrl.approach_limit.touch_speed


def test_pressing_stops_at_the_force_limit():
    """A position reference 30 mm inside a 3.5 N/mm surface: without the limit the tool presses
    well past 30 N; with it the estimated force is held near force_limit."""
    from scp_wbc.robot import load_robot

    robot = load_robot("iiwa14")
    _, _, f_off, _, _ = _dive(robot, limit_on=False, height=0.005, depth=0.03, spring=3500.0, ticks=1500)
    _, _, f_on, ctrl, sts = _dive(robot, limit_on=True, height=0.005, depth=0.03, spring=3500.0, ticks=1500)
    assert f_off.max() > 40.0
    assert f_on.max() < ctrl.approach_limit.force_limit + 5.0
    assert f_on[-300:].mean() > 0.8 * ctrl.approach_limit.force_limit  # it presses, up to the limit


def _press_with_unseen_moment(robot, contact_force, ticks=3000):
    """Force control at 12 N on a 3 N/mm surface 3 mm below the tool, whose contact also exerts a
    moment (0.3 m x the normal force, about n x the tool's x axis) that the normal force does not
    describe, as a tilted blade's edge does. Returns the surface force (N) and whether the row
    bound, per tick of the last second, and the last force command (N)."""
    cfg = ControllerConfig()
    cfg.approach_limit.contact_force = contact_force
    ctrl = WholeBodyController(robot, cfg)
    plant = PinPlant(robot)
    q0 = robot.q_home.copy()
    plant.reset(q0)
    ctrl.reset(q0)
    T0 = robot.frame_pose(q0)
    n = -T0[:3, 2]
    axis = np.cross(n, T0[:3, 0])
    p_c = T0[:3, 3] - 0.003 * n
    target = T0.copy()
    target[:3, 3] = p_c
    contact = ContactFrame(point=p_c, normal=n, active=True)
    force, bound, tau_meas = [], [], None
    for _ in range(ticks):
        tau, st = ctrl.update(plant.q, plant.dq, tau_meas, Reference(pose=target, force_normal=12.0), contact)
        bound.append("approach" in st.active_limits)
        f = 3000.0 * max(0.0, -float(n @ (ctrl.state.p - p_c)))
        force.append(f)
        plant.step(tau, external=ctrl.state.J.T @ np.concatenate([n * f, 0.3 * f * axis]))
        tau_meas = plant.applied_torque
    return np.array(force[-1000:]), np.array(bound[-1000:]), st.force_command


def test_pressing_is_not_held_below_the_force_reference():
    """A contact wrench the row does not count leaves the force task pushing harder than the
    force it measures. Counting that push as an acceleration into the surface, the row binds for
    good, cancels the force task's integral and the force settles well below 12 N; with the push
    faded out in contact the row lets go and the force comes to the reference."""
    from scp_wbc.robot import load_robot

    robot = load_robot("iiwa14")
    f_old, bound_old, cmd_old = _press_with_unseen_moment(robot, contact_force=None)
    f_new, bound_new, _ = _press_with_unseen_moment(robot, contact_force=3.0)
    assert bound_old.mean() > 0.9 and f_old.mean() < 11.0 and cmd_old > 18.0
    assert bound_new.mean() < 0.1 and abs(f_new.mean() - 12.0) < 0.5
    assert f_new.max() < 13.0  # and it does not overshoot to get there


def test_nothing_changes_while_the_bound_holds(robot):
    """A slow move with the surface 0.5 m away: the torque is bit for bit the one without the limit."""
    q = robot.q_home
    T = robot.frame_pose(q)
    n = -T[:3, 2]
    contact = ContactFrame(point=T[:3, 3] - 0.5 * n, normal=n, active=False)
    T1 = T.copy()
    T1[:3, 3] += [0.02, -0.01, 0.01]
    taus = []
    for on in (False, True):
        cfg = ControllerConfig()
        cfg.approach_limit.active = on
        ctrl = WholeBodyController(robot, cfg)
        plant = PinPlant(robot)
        plant.reset(q)
        ctrl.reset(q)
        out = []
        for _ in range(200):
            tau, st = ctrl.update(plant.q, plant.dq, plant.applied_torque, Reference(pose=T1), contact)
            assert "approach" not in st.active_limits
            plant.step(tau)
            out.append(tau)
        taus.append(np.array(out))
    assert np.array_equal(taus[0], taus[1])


def test_an_infeasible_bound_keeps_the_joint_limited_solution(robot):
    """When the QP with the row fails, the solution without it (which respects the joint limits)
    is applied and the status says so; the controller does not fall back to the safe torque."""
    q = robot.q_home
    T = robot.frame_pose(q)
    n = -T[:3, 2]
    contact = ContactFrame(point=T[:3, 3] - 0.002 * n, normal=n, active=False)
    target = T.copy()
    target[:3, 3] -= 0.05 * n
    dq = np.zeros(robot.n)
    out = {}
    for name in ("off", "failing"):
        cfg = ControllerConfig()
        cfg.approach_limit.active = name != "off"
        ctrl = WholeBodyController(robot, cfg)
        ctrl.reset(q)
        if name == "failing":
            ctrl._qp_approach.solve = lambda *a, **k: QPResult(None, False, 0, 0.0, "infeasible")
        out[name] = ctrl.update(q, dq, None, Reference(pose=target), contact)
    tau_off, _ = out["off"]
    tau, st = out["failing"]
    assert "approach (infeasible)" in st.active_limits and not st.fallback
    assert np.array_equal(tau, tau_off)


def test_approach_limit_block_is_read_strictly():
    cfg = from_dict(ControllerConfig, {"approach_limit": {"touch_speed": 0.02, "force_limit": 25.0}}, "task.yaml")
    from scp_wbc.robot import load_robot

    ctrl = WholeBodyController(load_robot("iiwa14"), cfg)
    assert (ctrl.approach_limit.touch_speed, ctrl.approach_limit.force_limit) == (0.02, 25.0)
    with pytest.raises(ConfigError, match="approach_limit"):
        from_dict(ControllerConfig, {"approach_limit": {"touch_sped": 0.02}}, "task.yaml")
    assert not cfg.approach_limit.external_torque and cfg.approach_limit.contact_force is None
    assert WholeBodyController(load_robot("iiwa14"), cfg).approach_limit.contact_force is None
    on = from_dict(ControllerConfig, {"approach_limit": {"contact_force": 3.0}}, "task.yaml")
    assert WholeBodyController(load_robot("iiwa14"), on).approach_limit.contact_force == 3.0
    with pytest.raises(ConfigError, match="approach_limit.contact_force"):
        from_dict(ControllerConfig, {"approach_limit": {"contact_force": 0.0}}, "task.yaml")
    with pytest.raises(ConfigError, match="approach_limit.brake_time"):
        from_dict(ControllerConfig, {"approach_limit": {"brake_time": 0.0}}, "task.yaml")
