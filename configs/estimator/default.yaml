# vtloc's estimator. Every key is optional; the values here are the defaults.
keyframe_travel_m: 0.003          # a keyframe every 3 mm of hand travel (about every camera frame at 0.1 m/s)
keyframe_rotation_deg: 1.0
stamp_tolerance_ns: 500000        # 0.5 ms: a measurement this close to a keyframe is taken at it
robot_state_buffer: 512
max_state_gap_ns: 50000000        # FK is not interpolated across a wider gap (dropped robot states)
max_extrapolation_ns: 20000000    # FK extrapolated at most 20 ms past the newest robot state
play_deg: 0.3                     # wrist play per axis (sim sessions take their scenario's play.play_deg)
play_pivot_hand_m: [0.0, 0.0, -0.17]  # the wrist centre, 17 cm behind the TCP (scenario play.lever_m)
fk_translation_sigma_m: 0.0001
odometry: true                    # FK-delta between factors; with per-frame play they overlap the priors,
odometry_rotation_sigma_deg: 0.6  # so their sigma is looser than sqrt(2) x play
odometry_translation_sigma_m: 0.0005
self_calibration: true            # cameras' hand_T_cam and latency, and the gel mount, estimated too
weak_object_prior_rotation_sigma_rad: 3.0
weak_object_prior_translation_sigma_m: 3.0
underconstrained_sigma: 1000.0
heading_min_baseline_m: 0.002
heading_min_sigma_rad: 0.001      # ~0.06°: a POE far outside the image never claims more than this
camera_robust: none
camera_huber_k: 3.0
heading_robust: huber
heading_huber_k: 3.0
tactile_robust: none              # outliers are gated instead; redescending kernels reject good touches
tactile_huber_k: 3.0
tactile_rel_eig_tol: 1.0e-6
tactile_max_information: 1.0e+12
gate_probability: 0.999           # chi-square quantile per rank: 22.46 for 6 DoF
gate_extra_updates: 2
relinearize_threshold: 0.01
relinearize_skip: 1
max_live_keyframes: 150           # fixed lag keeps each update's cost flat; O is never marginalized
marginalize_chunk: 50
batch_max_iterations: 100
batch_relative_error_tol: 1.0e-10
