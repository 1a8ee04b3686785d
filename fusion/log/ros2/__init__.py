"""ROS 2 bags as vtloc inputs, and estimates as a ROS 2 bag, with rosbags (no ROS installation).

``bag`` (``Ros2Bag``: a bag read as a vtloc log), ``topic_map`` (which topic feeds which input, from
``configs/ros2/``), ``inputs`` (the map applied to a bag, and what is missing), ``stream`` (the record
pass), ``messages`` (ROS messages ↔ arrays: the one place with ROS conventions), ``typestore``,
``tf_tree``, ``kinematics`` (UR forward kinematics for /joint_states), ``rig`` (the rig completed from
camera_info and /tf_static), ``copy`` (records as vtloc messages for a replay output) and ``export`` (the
estimates of a replay as a ROS 2 bag).

May import ``frontends``, ``fusion.log`` and ``fusion.eval``. Never ``sim``.
"""
