# A calibration session in a real cell: a ChArUco board on the table with a calibration block standing on
# it, the board views and touches of the block's domes (see sim/world/calibration.py), with every error of
# a real cell (the `cell` block, as in cell.yaml): the images are rendered from the truth, the log records
# what a real cell records, and its metadata holds the truth each calibration command is scored against.
name: handeye
description: "A hand-eye, latency and gel-mount calibration session in a real cell"
object: calibration_block
placement: { x_m: 0.5, y_m: 0.0, yaw_deg: 0.0 }     # the block, at the board's centre
table: { center_m: [0.5, 0.0], size_m: [4.0, 4.0], z_m: 0.0, texture_seed: 7, texture_px: 1024, texture_tile_m: 0.5 }
robot_rate_hz: 500.0
goal_error: { fixed_m: [0.0, 0.0], random_max_m: 0.0 }
play: { play_deg: 0.25, lever_m: 0.17, drift_deg: 0.0, drift_length_m: 0.2 }   # the approach scenarios' play
camera_noise:
  rgb_noise_dn: 2.0
  depth_noise_scale: 1.0
  depth_quantization_mm: 1
  defocus_blur: true
  max_blur_sigma_px: 6.0
touch: { standoff_mm: 2.0, press_depth_mm: 1.0, speed_mps: 0.005, hold_s: 0.1, gelsight_noise_dn: 7.0, max_travel_m: 0.15 }
calibration:
  board: "charuco:9x7,30,22,DICT_4X4_50"
  board_placement: { x_m: 0.5, y_m: 0.0, yaw_deg: 0.0 }
  board_thickness_mm: 3.0
  print_dn: [25.0, 200.0]
  views: { count: 20, distance_m: [0.26, 0.32], max_tilt_deg: 20.0, min_tilt_deg: 6.0, max_yaw_deg: 60.0,
           pivot_m: 0.1, min_visible: 0.6, hold_s: 0.8, speed_mps: 0.1, turn_dps: 30.0 }
  touches: { count: 8, max_tilt_deg: 6.0, spread_mm: 4.5, standoff_mm: 3.0, press_mm: 1.0, speed_mps: 0.005,
             hold_s: 1.0 }
cell:
  latency: { camera_ms: 50.0, per_camera_ms: { rgbd: 66.0, wide: 40.0 }, jitter_ms: 2.0, gelsight_ms: 40.0 }
  hand_eye: { translation_mm: 1.5, rotation_deg: 0.45 }
  gel_mount: { translation_mm: 0.5, rotation_deg: 0.3 }
  intrinsics: { focal_rel: 0.003, principal_point_px: 2.0 }
  depth: { stereo: true, disparity_noise_px: 0.08, baseline_m: 0.05, scale_bias_rel: 0.01, object_holes: 0.1 }
  kinematics: { error_mm: 0.6, wavelength_m: 0.6 }
  lighting: { gain_variation: 0.1, specular: 0.6, shadow: 0.4 }
  # other objects on the table, off the board (a cell is cleared for its calibration, not tidied)
  clutter: { objects: 3, min_distance_m: 0.16, max_distance_m: 0.3 }
  # the block is a calibration artifact, machined to a few micrometres: it is its mesh
  part: { scale_rel: 0.0, surface_mm: 0.0 }
  gel_unit: { brightness_rel: 0.05, gel_distance_mm: 0.1 }
# What the recorded rig claims (as in cell.yaml): the latencies unknown, the mounts known to about the size
# of their errors.
rig_uncertainty:
  cameras:
    rgbd: { latency_ms: 0.0, latency_sigma_ms: 70.0, hand_T_cam_sigma_mm: 0.9, hand_T_cam_sigma_deg: 0.26,
            focal_sigma_rel: 0.003, principal_point_sigma_px: 1.4, depth_scale_sigma_rel: 0.01 }
    wide: { latency_ms: 0.0, latency_sigma_ms: 70.0, hand_T_cam_sigma_mm: 0.9, hand_T_cam_sigma_deg: 0.26,
            focal_sigma_rel: 0.003, principal_point_sigma_px: 1.4 }
  gelsight: { latency_ms: 0.0, latency_sigma_ms: 70.0, hand_T_gel_sigma_mm: 0.3, hand_T_gel_sigma_deg: 0.17 }
  kinematics_sigma_mm: 0.35
