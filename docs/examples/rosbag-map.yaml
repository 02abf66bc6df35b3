# MAP.yaml for `rovertrack import rosbag OUT BAG... --map rosbag-map.yaml`
# (docs/dataset-format.md, "Importing ROS bags"). A rover with a Navcam-like stereo pair on a
# pan/tilt mast and a front hazcam pair, logged by a ROS 1 or ROS 2 system.

# The body frame of the logs (ROS FLU: x forward, y left, z up); it becomes the traverse's
# `rover` frame (FRD: x forward, y right, z down).
rover_frame: base_link
# Optional: the pose messages' header.frame_id must be this (ENU); it becomes `world` (NED).
world_frame: odom

# One entry per camera; the name is the traverse's camera name (a file name).
cameras:
  mast_left:
    image: /mast/left/image_raw          # sensor_msgs/Image or sensor_msgs/CompressedImage
    info: /mast/left/camera_info         # sensor_msgs/CameraInfo (plumb_bob, rational_polynomial, equidistant)
    frame: mast_left_optical_frame       # optional: its tf frame (default: the CameraInfo's frame_id)
    bits: 12                             # optional: 12-bit data in mono16 (default 8 or 16 by encoding)
  mast_right:
    image: /mast/right/image_raw
    info: /mast/right/camera_info
    bits: 12
  hazcam_front_left:
    image: /hazcam/front/left/image_raw/compressed
    info: /hazcam/front/left/camera_info
  hazcam_front_right:
    image: /hazcam/front/right/image_raw/compressed
    info: /hazcam/front/right/camera_info

stereo_pairs:
  mast: [mast_left, mast_right]
  hazcam_front: [hazcam_front_left, hazcam_front_right]

# The mast: each joint's /joint_states name, the tf frame it moves (its URDF child link) and its
# axis in that frame (URDF <axis>); optional limits (URDF <limit>) for exact pointing.
mast:
  pan: {joint: mast_pan_joint, frame: mast_pan_link, axis: [0.0, 0.0, 1.0],
        limits_rad: [-3.054, 3.054]}
  tilt: {joint: mast_tilt_joint, frame: mast_tilt_link, axis: [0.0, 1.0, 0.0],
         limits_rad: [-1.396, 1.396]}

arm_base: arm_base_link                  # optional: the instrument arm's base frame

topics:
  pose: /odom                            # nav_msgs/Odometry or geometry_msgs/PoseWithCovarianceStamped
  truth: /ground_truth                   # optional: Odometry, PoseWithCovarianceStamped or PoseStamped
  tf: /tf                                # the defaults
  tf_static: /tf_static
  joint_states: /joint_states

pairing:
  tolerance_s: 0.05                      # images of one frame: within this of the frame's first
  pose_tolerance_s: 0.5                  # poses and joint angles: within this of a frame's time

stops:
  # topic: /drive_count                  # or: a std_msgs integer topic whose value is the stop
  speed_mps: 0.01                        # standing still: under this speed...
  rate_radps: 0.005                      # ...and this turn rate...
  min_duration_s: 2.0                    # ...for at least this long

# Optional: stage from a frame on (frames before the first key are "approach"); without it the
# rule is: frame 0 panorama, the first stop where a body camera images handoff, body-camera-only
# frames of later stops base_placement, every other frame approach.
stages:
  0: panorama
  1: approach
  9: handoff
  11: base_placement

# Optional (--designate FRAME CAMERA U V overrides it).
designation: {frame: 0, camera: mast_left, pixel: [511.5, 380.25]}
# Optional: the true target in the world frame (x north, y east, z down), metres.
target: {position_world_m: [8.1, 0.4, 0.12]}
