"""MuJoCo world: task surfaces, tools, scene building, the torque-controlled plant, cameras."""
