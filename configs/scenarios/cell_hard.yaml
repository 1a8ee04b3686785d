# A real cell at the upper end of its errors.
# The paper's scenario with every error a real cell has (see sim/world/cell.py): the images are rendered
# from the truth, the log records what a real cell records.
name: cell_hard
description: "A real cell at the upper end of its errors"
object: box_cutter
placement: { x_m: 0.5, y_m: 0.0, yaw_deg: 20.0 }
placements:
  - { x_m: 0.45, y_m: -0.10, yaw_deg: -35.0 }
  - { x_m: 0.55, y_m: 0.12, yaw_deg: 80.0 }
table: { center_m: [0.5, 0.0], size_m: [4.0, 4.0], z_m: 0.0, texture_seed: 7, texture_px: 1024, texture_tile_m: 0.5 }
start_height_m: 1.0
waypoints: 100
hand_speed_mps: 0.1        # 30 Hz cameras: a frame every 3.3 mm of travel
robot_rate_hz: 500.0       # a UR e-Series streams its state at 500 Hz
goal_error: { fixed_m: [0.0, 0.0], random_max_m: 0.10 }
play:
  # Calibrated against the paper's POE table with `vtloc bench poe --full --methods paper`
  # (sim world, box_cutter, rgbd camera, waypoints 0-75, 8 descents; Algorithm 1 on the pair of frames that
  # spans each window). Paper's-method spread std [x, y] px:
  #   window       1 cm        5 cm       7.5 cm     10 cm      15 cm      20 cm
  #   paper     (284, 98)  (146, 60)  (62, 55)   (19, 27)   (21, 20)   (17, 15)
  #   0.30 deg  (188, 159) (58, 59)   (41, 41)   (31, 28)   (26, 21)   (72, 51)
  #   0.25 deg  (168, 149) (47, 48)   (34, 34)   (26, 23)   (21, 18)   (55, 17)
  # 0.25 deg puts the 10 cm row within 1.5x of the paper's (x 1.35x, y 0.86x) and the 1 cm row within 2x
  # (0.59x, 1.52x); at 0.30 deg the 10 cm x std is 1.62x. The 20 cm row suffers from flow across a 1.3-1.8x
  # scale change late in the descent (flow breaks beyond about 1.2x).
  play_deg: 0.25
  lever_m: 0.17            # wrist centre to TCP
  drift_deg: 0.0
  drift_length_m: 0.2
camera_noise:
  rgb_noise_dn: 2.0
  depth_noise_scale: 1.0
  depth_quantization_mm: 1
  defocus_blur: true
  max_blur_sigma_px: 6.0
touch:
  standoff_mm: 2.0
  press_depth_mm: 1.0
  speed_mps: 0.005
  hold_s: 0.1
  gelsight_noise_dn: 7.0
  max_travel_m: 0.15
speed_modulation: 0.5
speed_modulation_period_m: 0.1
cell:
  latency: { camera_ms: 130.0, per_camera_ms: { rgbd: 200.0, wide: 130.0 }, jitter_ms: 15.0, gelsight_ms: 130.0 }
  hand_eye: { translation_mm: 3.0, rotation_deg: 1.0 }
  gel_mount: { translation_mm: 1.0, rotation_deg: 0.5 }
  intrinsics: { focal_rel: 0.01, principal_point_px: 5.0 }
  depth: { stereo: true, disparity_noise_px: 0.08, baseline_m: 0.05, scale_bias_rel: 0.02, object_holes: 0.3 }
  kinematics: { error_mm: 2.0, wavelength_m: 0.6 }
  lighting: { gain_variation: 0.25, specular: 1.0, shadow: 0.6 }
  clutter: { objects: 5, min_distance_m: 0.06, max_distance_m: 0.2 }
  part: { scale_rel: 0.01, surface_mm: 0.5 }
  gel_unit: { brightness_rel: 0.1, gel_distance_mm: 0.3 }
# What the recorded rig claims about its calibration (its calibration_uncertainty block): the user of such a
# cell does not know the latencies, and knows the mounts to about the size of their errors (per axis).
rig_uncertainty:
  cameras:
    rgbd: { latency_ms: 0.0, latency_sigma_ms: 150.0, hand_T_cam_sigma_mm: 1.7, hand_T_cam_sigma_deg: 0.58,
            focal_sigma_rel: 0.01, principal_point_sigma_px: 3.5, depth_scale_sigma_rel: 0.02 }
    wide: { latency_ms: 0.0, latency_sigma_ms: 150.0, hand_T_cam_sigma_mm: 1.7, hand_T_cam_sigma_deg: 0.58,
            focal_sigma_rel: 0.01, principal_point_sigma_px: 3.5 }
  gelsight: { latency_ms: 0.0, latency_sigma_ms: 150.0, hand_T_gel_sigma_mm: 0.6, hand_T_gel_sigma_deg: 0.3 }
  kinematics_sigma_mm: 1.2
