# The paper's setting (Chaudhury et al., RA-L 2022).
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
