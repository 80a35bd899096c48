"""Execution methods: policy intents -> 1 kHz controller references (SCP and the paper's baselines).

``scp`` maps intents on the demonstrations' surface model and runs AL-DMP + Geo-DMP with
normal alignment and force regulation; ``dp`` executes the intents directly; ``mdp`` fits
movement primitives to the raw intents; ``acp`` adds predicted stiffness and a virtual target
under a Cartesian impedance law; ``expert`` is the scripted operator.
"""

from scp_wbc.methods.base import Command, Intents, Method, MethodError, RobotState, Segment
from scp_wbc.methods.registry import LEARNED, METHODS, UnknownMethodError, make_method, method_names

__all__ = ["Command", "Intents", "Method", "MethodError", "RobotState", "Segment", "LEARNED", "METHODS",
           "UnknownMethodError", "make_method", "method_names"]
