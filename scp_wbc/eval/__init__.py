"""Evaluation: run logs, the paper's metrics (Succ, AWT, SAE, acceleration, curvature), trials."""
