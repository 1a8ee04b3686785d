# The paper's setting (Chaudhury et al., RA-L 2022; DESIGN §4, §5.2, §7).
# A 1 m, 100-waypoint approach to an object on a dark textured table, with the planned goal off by up to
# ±10 cm and unmeasured wrist play that kinematics does not see.
name: paper
description: "The paper's setting: 1 m approach, goal off by up to 10 cm, wrist play, sensor noise"
object: box_cutter
placement: { x_m: 0.5, y_m: 0.0, yaw_deg: 20.0 }
placements:
  - { x_m: 0.45, y_m: -0.10, yaw_deg: -35.0 }
  - { x_m: 0.55, y_m: 0.12, yaw_deg: 80.0 }
table: { center_m: [0.5, 0.0], size_m: [4.0, 4.0], z_m: 0.0, texture_seed: 7, texture_px: 1024, texture_tile_m: 0.5 }
start_height_m: 1.0
waypoints: 100
hand_speed_mps: 0.1        # 30 Hz cameras: a frame every 3.3 mm of travel
robot_rate_hz: 125.0
goal_error: { fixed_m: [0.0, 0.0], random_max_m: 0.10 }
play:
  # Calibrated against the paper's POE table (DESIGN §4, §5.1) with `vtloc bench poe --trials 2 --methods
  # paper` (sim world, box_cutter, rgbd camera, waypoints 0-75). Paper's-method spread std [x, y] px:
  #   window       1 cm        5 cm       7.5 cm     10 cm      15 cm      20 cm
  #   paper     (284, 98)  (146, 60)  (62, 55)   (19, 27)   (21, 20)   (17, 15)
  #   0.30 deg  (188, 145) (94, 76)   (70, 54)   (77, 56)   (55, 41)   (65, 42)
  #   0.15 deg  (137, 128) (77, 54)   (54, 40)   (61, 41)   (48, 31)   (59, 23)  (before the random-tile fix)
  # The 1 cm row is within 2x; the 10 cm row is NOT within 1.5x at either value and barely moves with
  # play: beyond ~5 cm the paper's estimator is limited by its tile/paraboloid step here, not by play.
  # 0.3 deg (the design study's value) is kept, as it keeps the 1 cm row in range.
  play_deg: 0.3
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
