# The common rig recorded with ROS 2: the UR ROS 2 driver, a RealSense (realsense2_camera) on the hand as
# the rig's depth camera, and a GelSight Mini. Copy this file to map your own topics and frames, and pass
# it with --map. Topics without a leading / are relative to their binding's namespace.
name: default
rig: ur5e_collocated          # rig name or YAML: the GelSight, the mounts; intrinsics come from camera_info
distro: auto                  # the bag's ROS distribution when it records one, else jazzy
world_frame: base_link
hand_frame: tool0
tf_static_topic: /tf_static
kinematics:
  source: tf                  # tf | tool0_controller | joint_states
  tf_topic: /tf
  joint_states_topic: /joint_states     # by joint name: the driver does not publish in URDF order
  joint_names: [shoulder_pan_joint, shoulder_lift_joint, elbow_joint, wrist_1_joint, wrist_2_joint,
                wrist_3_joint]
  model: ur5e                 # the UR5e's default DH parameters, or a kinematics YAML (ur_calibration's)
  stamp: { source: header, offset_ms: 0.0 }
cameras:
  rgbd:                       # the rig camera this RealSense is
    namespace: /camera/camera
    color: [color/image_raw, color/image_raw/compressed]
    depth: [aligned_depth_to_color/image_raw, aligned_depth_to_color/image_raw/compressedDepth]
    camera_info: color/camera_info
    frame: camera_color_optical_frame
    extrinsics: rig           # rig: hand_T_cam from the rig, from /tf_static where the rig leaves it out
    depth_scale_mm: 1.0       # realsense2_camera publishes 16UC1 in millimetres
    pair_tolerance_ms: 15.0
    color_stamp: { source: header, offset_ms: 0.0 }
    depth_stamp: { source: header, offset_ms: 0.0 }
gelsight:
  image: [/gsmini/image_raw, /gsmini/image_raw/compressed]
  encoding: auto              # auto | bgr8 | rgb8 (passthrough frames from OpenCV are bgr8)
  stamp: { source: header, offset_ms: 0.0 }
time_range: { start_s: null, end_s: null }    # seconds after the bag's first message
reorder_window_s: 0.5
