# tasks/windscreen.yaml with controller.approach_limit.contact_force set (results/README.md
# section 12); everything else as there.
# Aircraft windscreen cleaning: a steep, doubly curved panel raked 50 deg from vertical,
# facing the robot, cleaned with a squeegee whose blade must touch along its whole length.
# Local x runs up the panel, local y sideways. Surface pose is relative to the robot base.
name: windscreen
description: Squeegee foaming cleaner off a doubly curved, steep windscreen panel.
surface:
  type: windscreen
  size: [0.34, 0.46]
  pose: {xyz: [0.68, 0.0, 0.42], rpy_deg: [0.0, -40.0, 0.0]}
  params:
    radius_x: 1.0               # m, curvature radius up the panel
    radius_y: 0.8               # m, curvature radius sideways
    asymmetry: 0.08             # 1/m^2: h += asymmetry * x^3
    twist: 0.04                 # 1/m:   h += twist * x * y
tool:
  type: squeegee
  mass: 0.30
  handle_length: 0.06
  friction: 0.25
  squeegee:
    blade_length: 0.20
    blade_width: 0.008
    blade_height: 0.05
    segments: 5
    segment_mass: 0.01
    stiffness: 3000.0           # N/m for the whole lip
    damping: 20.0
    travel: 0.012
    end_zone: 0.2
contact:
  force_ref: 12.0
  force_band: [5.0, 25.0]
  over_force: 40.0
  nominal_angle_deg: 20.0
  angle_tol_deg: 8.0
stains:
  count: [1, 3]
  kinds: [blob, stroke]
  margin: 0.05
  color: [0.92, 0.92, 0.85]
controller:
  mode: qp
  frame: {frame: surface, weight_tangential: 1.0, weight_normal: 1.0, weight_orientation: 1.0,
          kp_position: 400.0, kp_orientation: 600.0}
  normal_alignment: {weight: 2.0, kp: 600.0}
  force: {force_ref: 12.0, kp: 0.3, ki: 8.0, leak: 0.5, max_force: 35.0}
  posture: {weight: 0.001, kp: 25.0}
  # the approach limit lets the force task's excess go once the tool presses (3 N on)
  approach_limit: {contact_force: 3.0}
approach: {height: 0.05, xy: [0.0, 0.0]}
episode: {time_budget: 60.0, policy_hz: 10.0, record_hz: 120.0}
# the fixed cameras stand close enough that the surface fills about two thirds of their view
# (the committed policy was trained on images taken so; scp-wbc tasks check T shows the views)
cameras: {size: [96, 96], names: [wrist, front, side], framing: 0.75}
# SCP execution (scp_wbc.methods.scp.SCPConfig): the squeegee lifts between lanes as the policy
# asks (SCPConfig's free_distance), but stays off the glass at most 4 s (the demonstrations'
# lifts last up to 3.6 s), then SCP puts it back on
scp: {lift_time: 4.0}
