"""The scripted operator (the paper's human teleoperator) behind the common method interface.

It needs no policy: it looks at the true surface and the stain cells like a human would and
produces, every tick, the reference and contact frame the controller tracks. Running it under
the same closed loop as the learned methods gives the upper reference of every table.
"""

from __future__ import annotations

from typing import Any

import numpy as np

from scp_wbc.methods.base import Command, Intents, Method, MethodError, RobotState, Segment


class ExpertMethod(Method):
    """:class:`scp_wbc.expert.operator.ScriptedOperator` as a :class:`Method`."""

    name = "expert"
    uses_policy = False

    def __init__(self, dt: float = 1e-3, config: Any = None) -> None:
        super().__init__(dt)
        self.config = config
        self.operator: Any = None
        self._loop: Any = None

    def attach(self, loop: Any, stains: Any, seed: int) -> None:
        """Called by the runner once the plant exists: the operator sees the true surface."""
        from scp_wbc.expert.operator import ScriptedOperator

        self._loop = loop
        self.operator = ScriptedOperator(loop.task, loop.plant.surface, stains, np.random.default_rng([seed, 0x5C5E]),
                                         dt=self.dt, config=self.config)
        self.operator.reset(loop.plant.tool_pose(), 0.0)

    def plan(self, intents: Intents, robot_state: RobotState, t: float) -> Segment:
        raise MethodError("the expert plans its own strokes; it takes no intents")

    def reference(self, t: float) -> Command:
        if self.operator is None:
            return super().reference(t)
        ref, cf = self.operator.step(t, self._loop.plant.tool_pose())
        cmd = Command(pose=ref.pose, twist=ref.twist, accel=ref.accel, force_normal=ref.force_normal)
        if cf is not None:
            cmd.contact_point, cmd.contact_normal, cmd.contact_active = cf.point, cf.normal, bool(cf.active)
        return cmd

    @property
    def finished(self) -> bool:
        return bool(self.operator is not None and self.operator.done)
