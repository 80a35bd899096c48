# Free-form surface wiping: smooth bumps and saddle-like regions, several cm of relief over
# ~0.45 m, wiped with a sponge. Surface pose is relative to the robot base.
# Your own CAD surface: replace the surface block with e.g.
#   surface:
#     type: mesh
#     path: my_part.obj            # STL or OBJ, relative to this file; read as a height field
#     params: {scale: 0.001}       # file units -> m
#     pose: {xyz: [0.60, 0.0, 0.18], rpy_deg: [0.0, 0.0, 0.0]}   # size defaults to the footprint
name: freeform
description: Wipe stains off a smooth free-form surface (bumps and saddles) with a sponge.
surface:
  type: bumps
  size: [0.34, 0.42]
  pose: {xyz: [0.60, 0.0, 0.18], rpy_deg: [0.0, 0.0, 0.0]}
  params:
    saddle: 0.15                # 1/m: h += saddle * (x^2 - y^2)
    bumps:
      - {center: [-0.08, -0.10], height: 0.040, sigma: [0.07, 0.06]}
      - {center: [0.08, 0.10], height: 0.035, sigma: [0.06, 0.08]}
      - {center: [0.09, -0.12], height: -0.020, sigma: [0.06, 0.06]}
      - {center: [-0.10, 0.12], height: 0.020, sigma: [0.05, 0.05]}
tool:
  type: sponge
  mass: 0.25
  handle_length: 0.06
  friction: 0.35
  sponge:
    size: [0.08, 0.06]
    thickness: 0.035
    stiffness: 987.0
    stiffness_cubic: 4.0e+6
    damping: 12.0
    travel: 0.025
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
  color: [0.45, 0.25, 0.05]
controller:
  mode: qp
  frame: {frame: surface, weight_tangential: 1.0, weight_normal: 1.0, weight_orientation: 0.5,
          kp_position: 400.0, kp_orientation: 400.0}
  normal_alignment: {weight: 1.0, kp: 400.0}
  force: {force_ref: 10.0, kp: 0.3, ki: 8.0, leak: 0.5, max_force: 40.0}
  posture: {weight: 0.001, kp: 25.0}
  # off here: the limit measures the tool's height from the tangent plane of SCP's surface model
  # under the reference, which on the bumps and saddles misjudges it; with it SCP cleaned 8 of the
  # 20 trials it cleaned 13 of without it (README, "the surface approach limit")
  approach_limit: {active: false}
approach: {height: 0.05, xy: [0.0, 0.0]}
episode: {time_budget: 50.0, policy_hz: 10.0, record_hz: 120.0}
# the fixed cameras stand close enough that the surface fills about two thirds of their view
# (the committed policy was trained on images taken so; scp-wbc tasks check T shows the views)
cameras: {size: [96, 96], names: [wrist, front, side], framing: 0.75}
# SCP execution (scp_wbc.methods.scp.SCPConfig): a sponge is wiped on, so intents up to 3 cm above
# the surface are held on it (fading out to free space at 6 cm), unless the policy predicts less
# than 2 N there: then it is a lift between stains (off the surface above 0.8-2 cm). The tool
# stays off at most 4 s (the demonstrations' lifts last up to 3.6 s), then SCP puts it back on.
scp: {free_distance: [0.03, 0.06], lift_force: 2.0, lift_time: 4.0}
# ACP execution (scp_wbc.methods.acp.ACPConfig): on this curved surface twice the stiffness across
# the tool's axis cleans more (60 trials: 22 against 12 at the default 1500 N/m; results/README.md
# section 48); on the windscreen it cleans fewer, so there the default stays.
acp: {tangential_stiffness: 3000.0}
