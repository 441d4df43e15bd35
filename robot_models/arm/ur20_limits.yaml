# Joint limits of robot_models/arm/ur20_suction.urdf, in joint order 1..6, and its DH
# parameters (the closed-form IK uses them; the URDF is built from the same numbers).
# Speeds: UR20 data sheet (120, 120, 150, 210, 210, 210 deg/s). Accelerations: not published by
# the vendor; three quarters of this project's UR10e values (see the URDF header).
joint_names: [shoulder_pan_joint, shoulder_lift_joint, elbow_joint, wrist_1_joint, wrist_2_joint, wrist_3_joint]
velocity_rad_s: [2.0944, 2.0944, 2.6180, 3.6652, 3.6652, 3.6652]
acceleration_rad_s2: [3.0, 3.0, 4.5, 6.0, 6.0, 6.0]
dh_m: {d1: 0.2363, a2: -0.8620, a3: -0.7287, d4: 0.2010, d5: 0.1593, d6: 0.1543}
