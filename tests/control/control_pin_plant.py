"""A minimal rigid-body plant on pinocchio (ABA, semi-implicit Euler, joint damping, torque clip)
for controller tests that do not need contacts."""

import numpy as np
import pinocchio as pin


class PinPlant:
    def __init__(self, robot, dt=1e-3, mass_scale=1.0):
        self.model = robot.model.copy()
        if mass_scale != 1.0:
            for i in range(1, self.model.njoints):
                I = self.model.inertias[i]
                self.model.inertias[i] = pin.Inertia(I.mass * mass_scale, I.lever, I.inertia * mass_scale)
        self.data = self.model.createData()
        self.robot = robot
        self.dt = dt
        self.q = robot.q_home.copy()
        self.dq = np.zeros(robot.n)
        self.applied_torque = np.zeros(robot.n)

    def reset(self, q, dq=None):
        self.q = np.array(q, float)
        self.dq = np.zeros_like(self.q) if dq is None else np.array(dq, float)

    def step(self, tau, external=None):
        tau = np.clip(tau, -self.robot.tau_max, self.robot.tau_max)
        self.applied_torque = tau
        total = tau - self.robot.damping * self.dq
        if external is not None:
            total = total + external
        ddq = pin.aba(self.model, self.data, self.q, self.dq, total)
        self.dq = self.dq + self.dt * ddq
        self.q = pin.integrate(self.model, self.q, self.dt * self.dq)
