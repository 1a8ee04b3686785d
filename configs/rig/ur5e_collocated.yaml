# The paper's rig (Chaudhury et al., RA-L 2022).
# hand = the UR5e TCP, placed at the centre of the gel surface, z along the approach (toward the object).
# Optical frames: x right, y down, z forward. Extrinsic rpy in degrees, translations in metres.
name: ur5e_collocated
cameras:
  - name: rgbd          # Intel RealSense L515 color + depth, 70 deg horizontal FOV
    width: 640
    height: 480
    fx: 457.0           # 320 / tan(35 deg)
    fy: 457.0
    cx: 319.5
    cy: 239.5
    distortion: [0.0, 0.0, 0.0, 0.0, 0.0]
    hand_T_cam: { translation_m: [0.06, 0.0, -0.04], rpy_deg: [0.0, 0.0, 0.0] }
    rate_hz: 30.0
    has_depth: true
    color_min_range_m: 0.15
    depth_min_range_m: 0.25
    depth_max_range_m: 3.0
    depth_noise_m: 0.002
  - name: wide          # USB RGB camera, Sony IMX291, 100 deg horizontal FOV
    width: 640
    height: 480
    fx: 268.5           # 320 / tan(50 deg)
    fy: 268.5
    cx: 319.5
    cy: 239.5
    distortion: [-0.28, 0.07, 0.0, 0.0, 0.0]
    hand_T_cam: { translation_m: [-0.06, 0.0, -0.04], rpy_deg: [0.0, 0.0, 0.0] }
    rate_hz: 30.0
    has_depth: false
    color_min_range_m: 0.12
gelsight:
  width: 640
  height: 480
  pixmm: 0.0295         # the real calibration set: an 18.9 x 14.2 mm field
  gel_distance_mm: 25.0
  hand_T_gel: { translation_m: [0.0, 0.0, -0.025], rpy_deg: [0.0, 0.0, 0.0] }
  calibration: default
  rate_hz: 30.0
  # How far one touch is trusted at best: the reconstruction's bias (calibration, Poisson drift), measured
  # through the simulated chain (`vtloc bench tactile --source gelsight`, and the objects' default contacts).
  systematic_rot_deg: 2.0   # through the chain: median rotation error 1.4° (textured) to 2.6° (flat)
  systematic_trans_mm: 0.3   # across the gel
  systematic_depth_mm: 0.6   # along the gel's axis
safety:
  workspace_min_m: [-0.8, -0.8, 0.0]
  workspace_max_m: [0.8, 0.8, 1.4]
  table_z_m: 0.0
  min_table_clearance_m: 0.0
  max_speed_mps: 0.25
  max_accel_mps2: 1.0
  contact_force_n: 15.0
calibration_uncertainty:
  # How well the numbers above are known (a camera left out gets these defaults): how late each stream's
  # stamps are and by how much that is known, the hand-eye and intrinsics errors, the gel mount's, and
  # the arm's absolute kinematic error. Fill it in from your calibration (`vtloc calibrate-*` write it).
  cameras:
    rgbd: { latency_ms: 0.0, latency_sigma_ms: 70.0, hand_T_cam_sigma_mm: 2.0, hand_T_cam_sigma_deg: 0.6,
            focal_sigma_rel: 0.003, principal_point_sigma_px: 2.0, depth_scale_sigma_rel: 0.01 }
    wide: { latency_ms: 0.0, latency_sigma_ms: 70.0, hand_T_cam_sigma_mm: 2.0, hand_T_cam_sigma_deg: 0.6,
            focal_sigma_rel: 0.003, principal_point_sigma_px: 2.0 }
  gelsight: { latency_ms: 0.0, latency_sigma_ms: 30.0, hand_T_gel_sigma_mm: 0.5, hand_T_gel_sigma_deg: 0.3 }
  kinematics_sigma_mm: 1.0
