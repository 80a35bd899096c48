# Franka Emika Panda from example-robot-data: 7 arm joints, fingers locked open.
name: panda
description: Franka Emika Panda (example-robot-data), fingers locked
urdf: example-robot-data:panda_description/urdf/panda.urdf
flange_frame: panda_hand_tcp
joints: [panda_joint1, panda_joint2, panda_joint3, panda_joint4, panda_joint5, panda_joint6, panda_joint7]
locked: {panda_finger_joint1: 0.02, panda_finger_joint2: 0.02}
base: {xyz: [0.0, 0.0, 0.0], rpy_deg: [0.0, 0.0, 0.0]}
q_home: [0.0, -0.3, 0.0, -2.2, 0.0, 2.0, 0.785]
damping: 0.5
friction: 0.0
# Franka's published joint acceleration limits (rad/s^2)
acceleration: [15.0, 7.5, 10.0, 12.5, 15.0, 20.0, 20.0]
# reflected rotor inertia per joint (kg m^2), shared by the plant and the controller model
armature: 0.02
