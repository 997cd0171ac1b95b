# Ground speeds of the two wheels of a differential drive (wheel angular rate times radius).
# No standard ROS message carries this with variances; sensor_msgs/JointState gives angular
# rates without the radius or any covariance.
std_msgs/Header header
# m/s, positive forwards
float64 left
float64 right
# (m/s)^2
float64 left_variance
float64 right_variance
