# Cell layout of the pallet preset: a EUR pallet (1200 x 800 mm, stack up to 1.2 m above the
# deck) served by a UR20-class arm on a 1.2 m riser; a wide inbound conveyor and a 6-place
# staging table for cartons up to 600 mm.
# World frame: floor plane z = 0, robot base axis through the origin; the pallet lies at +y
# with its long side tangential (bin x along -x, bin y towards the arm), the conveyor at -x,
# the staging table at -y.
# Poses: xyz in metres, rpy_deg in degrees (roll, pitch, yaw about fixed x, y, z).
# Paths are relative to robot_models/.
name: pallet
preset: pallet
robot:
  file: arm/ur20_suction.urdf
  limits: arm/ur20_limits.yaml
  base_frame: base_link
  tool_frame: tool_tip
  mount: {fixture: pedestal, frame: mount}
  # IK branch used to pick the home configuration (arm towards the pallet, elbow up, wrist down).
  nominal_q_deg: [-90, -90, 90, -90, -90, 0]
  home_tool_xyz: [0.0, 0.7, 1.9]
fixtures:
  - {name: floor, file: fixtures/floor.sdf, X_W: {xyz: [0, 0, 0]}}
  - {name: pedestal, file: fixtures/pedestal_1200.sdf, X_W: {xyz: [0, 0, 0]}}
  # pallet near edge 0.4 m from the base axis, centred on the y axis, deck top 144 mm; turned
  # 180 deg, so that the bin frame's origin (the corner the policies fill from) is the far corner
  # and stacks grow towards the arm: a carton is rarely lowered beside a taller stack between it
  # and the base, where the wrist (0.6 m above the tool tip, 0.26 m towards the base) would meet it
  - {name: pallet, file: fixtures/pallet_1200x800.sdf, X_W: {xyz: [0.6, 1.2, 0.144], rpy_deg: [0, 0, 180]}}
  # conveyor end 0.95 m from the base axis at -x, belt running along -x, belt top 0.7 m
  - {name: conveyor, file: fixtures/conveyor_800.sdf, X_W: {xyz: [-0.95, 0.15, 0.7], rpy_deg: [0, 0, 90]}}
  # staging table at -y, top 0.8 m, near edge 0.31 m from the base axis, centred, long side tangential
  - {name: staging_table, file: fixtures/staging_table_3x2_640.sdf, X_W: {xyz: [0.0, -0.95, 0.8]}}
  # camera 3.0 m above the floor over the pallet centre
  - {name: camera_mount, file: fixtures/camera_mount.sdf, X_W: {xyz: [0.0, 0.8, 3.0]}}
bin: {fixture: pallet, frame: bin_origin}
conveyor: {fixture: conveyor, frame: pick_point}
staging: {fixture: staging_table, frames: [slot_0, slot_1, slot_2, slot_3, slot_4, slot_5]}
camera: {fixture: camera_mount, frame: camera_optical}
