# The same platform camera as a ROS camera_calibration_parsers file, as written by
# `rosrun camera_calibration cameracalibrator.py` (no distortion: the sample is ideal).
image_width: 1280
image_height: 960
camera_name: receiver_front
camera_matrix:
  rows: 3
  cols: 3
  data: [1333.3333333333333, 0.0, 639.5, 0.0, 1333.3333333333333, 479.5, 0.0, 0.0, 1.0]
distortion_model: plumb_bob
distortion_coefficients:
  rows: 1
  cols: 5
  data: [0.0, 0.0, 0.0, 0.0, 0.0]
rectification_matrix:
  rows: 3
  cols: 3
  data: [1.0, 0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0, 1.0]
projection_matrix:
  rows: 3
  cols: 4
  data: [1333.3333333333333, 0.0, 639.5, 0.0, 0.0, 1333.3333333333333, 479.5, 0.0, 0.0, 0.0, 1.0, 0.0]
