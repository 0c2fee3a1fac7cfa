# KITTI raw (VW Passat B6 recording car): vehicle geometry relative to the Velodyne HDL-64E.
# The Velodyne is 1.73 m above the ground; the rear axle is about 0.81 m behind it (under
# the GPS/IMU) and the wheelbase is 2.71 m; the track is 1.55 m.
vehicle:
  track_width: 1.55
  front_axle_x: 1.9
  rear_axle_x: -0.81
  ground_z: -1.73
