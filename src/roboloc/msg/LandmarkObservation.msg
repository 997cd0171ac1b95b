# Planar range and bearing to a known landmark (camera, lidar feature), as roboloc fuses it.
# header.frame_id: the sensor frame; the bearing is counter-clockwise from its x axis.
std_msgs/Header header
# the landmark, as named in the map file
string id
# metres
float64 range
# radians, in [-pi, pi)
float64 bearing
# m^2 and rad^2
float64 range_variance
float64 bearing_variance
