"""Acceleration-level tasks: each has an error, its Jacobian and a least-squares QP objective."""

from scp_wbc.control.tasks.contact_force_task import ContactForceTask
from scp_wbc.control.tasks.damping_task import DampingTask
from scp_wbc.control.tasks.frame_task import FrameTask
from scp_wbc.control.tasks.normal_alignment_task import NormalAlignmentTask
from scp_wbc.control.tasks.posture_task import PostureTask
from scp_wbc.control.tasks.singularity_task import SingularityDampingTask
from scp_wbc.control.tasks.task import Task

__all__ = ["Task", "FrameTask", "NormalAlignmentTask", "ContactForceTask", "PostureTask", "DampingTask",
           "SingularityDampingTask"]
