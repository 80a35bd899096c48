# KUKA LBR iiwa 14 R820 (our URDF, public figures; see robots/iiwa14/README.md)
name: iiwa14
description: KUKA LBR iiwa 14 R820, 7 DoF, torque-controlled
urdf: iiwa14/iiwa14.urdf
flange_frame: flange
base: {xyz: [0.0, 0.0, 0.0], rpy_deg: [0.0, 0.0, 0.0]}
q_home: [0.0, 0.5, 0.0, -1.4, 0.0, 1.2, 0.0]
damping: 0.5
friction: 0.0
# published maximum joint accelerations (rad/s^2)
acceleration: [8.57, 8.57, 8.74, 11.36, 12.23, 15.72, 15.72]
# reflected rotor inertia per joint (kg m^2), shared by the plant and the controller model
armature: 0.02
# the controller and the IK keep the elbow bent (joint 4 at most -0.25 rad, short of the stretched
# singularity at 0): past it the arm folds the other way
limits:
  working_range: {joint_4: [-2.1, -0.25]}
