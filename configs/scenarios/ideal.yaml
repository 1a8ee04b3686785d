# No play, no noise, no blur, no goal error: every image follows exactly from the ground truth (for tests).
name: ideal
description: "Exact: no wrist play, no sensor noise, no blur, no goal error"
object: box_cutter
placement: { x_m: 0.5, y_m: 0.0, yaw_deg: 20.0 }
table: { center_m: [0.5, 0.0], size_m: [4.0, 4.0], z_m: 0.0, texture_seed: 7, texture_px: 1024, texture_tile_m: 0.5 }
start_height_m: 1.0
waypoints: 100
hand_speed_mps: 0.1
robot_rate_hz: 125.0
goal_error: { fixed_m: [0.0, 0.0], random_max_m: 0.0 }
play: { play_deg: 0.0, lever_m: 0.17, drift_deg: 0.0, drift_length_m: 0.2 }
camera_noise:
  rgb_noise_dn: 0.0
  depth_noise_scale: 0.0
  depth_quantization_mm: 1
  defocus_blur: false
  max_blur_sigma_px: 0.0
touch:
  standoff_mm: 2.0
  press_depth_mm: 1.0
  speed_mps: 0.005
  hold_s: 0.1
  gelsight_noise_dn: 0.0
  max_travel_m: 0.15
