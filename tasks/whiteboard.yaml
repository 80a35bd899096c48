# Whiteboard wiping: a horizontal board (table-like) in front of the robot, wiped with a sponge.
# Surface pose is relative to the robot base (world frame when the base is at the origin).
name: whiteboard
description: Remove marker traces from a flat whiteboard with a sponge.
surface:
  type: plane
  size: [0.32, 0.50]            # local x (away from the robot) x local y (sideways), m
  pose: {xyz: [0.58, 0.0, 0.15], rpy_deg: [0.0, 0.0, 0.0]}
tool:
  type: sponge
  mass: 0.25                    # rigid handle + backing plate, kg
  handle_length: 0.06
  handle_radius: 0.02
  friction: 0.35
  sponge:
    size: [0.10, 0.07]
    thickness: 0.03
    pad_mass: 0.03
    stiffness: 987.0            # foam: F = k (d + r) + k3 (d + r)^3 N, r = preload / k, d in m
    stiffness_cubic: 4.0e+6      # N/m^3: ~5 N at 4 mm, ~30 N at 15 mm
    damping: 12.0
    preload: 0.5
    travel: 0.02
    tilt_stiffness: 1.0         # pad tilt springs, relative to a uniform foam layer
contact:
  force_ref: 10.0
  force_band: [4.0, 25.0]
  over_force: 45.0
  angle_tol_deg: 15.0
stains:
  count: [1, 3]
  kinds: [stroke, blob, scribble]
  margin: 0.05
  color: [0.10, 0.15, 0.75]
controller:
  mode: qp
  frame: {frame: surface, weight_tangential: 1.0, weight_normal: 1.0, weight_orientation: 0.5,
          kp_position: 400.0, kp_orientation: 400.0}
  normal_alignment: {weight: 1.0, kp: 400.0}
  force: {force_ref: 10.0, kp: 0.3, ki: 8.0, leak: 0.5, max_force: 40.0}
  posture: {weight: 0.001, kp: 25.0}
approach: {height: 0.05, xy: [0.0, 0.0]}
episode: {time_budget: 40.0, policy_hz: 10.0, record_hz: 120.0}
# the fixed cameras stand close enough that the surface fills about two thirds of their view
# (the committed policy was trained on images taken so; scp-wbc tasks check T shows the views)
cameras: {size: [96, 96], names: [wrist, front, side], framing: 0.75}
# SCP execution (scp_wbc.methods.scp.SCPConfig): a sponge is wiped on, so intents up to 3 cm above
# the surface are held on it (fading out to free space at 6 cm), unless the policy predicts less
# than 2 N there: then it is a lift between stains (off the surface above 0.8-2 cm). The tool
# stays off at most 4 s (the demonstrations' lifts last up to 3.6 s), then SCP puts it back on.
# The primitive's bend limit (m/s^2) slows the reference ahead of the sharp turns and reversals
# the board's short strokes make at hand-overs (README, "The bend limit"); off, SCP's tool peaks
# above DP's here (5.19 against 4.89 m/s^2 on 40 trials), with it at 4.18.
scp: {free_distance: [0.03, 0.06], lift_force: 2.0, lift_time: 4.0, primitive: {max_accel: 4.5}}
