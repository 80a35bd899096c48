"""scp-wbc: whole-body control with a surface-constrained learned planner."""

__version__ = "0.1.0"
