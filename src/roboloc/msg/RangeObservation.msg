# A distance to a known beacon (e.g. a UWB anchor), as roboloc fuses it.
# header.frame_id: the frame of the tag on the robot (its lever arm comes from the config).
std_msgs/Header header
# the beacon, as named in the map file
string id
# metres, as measured (a configured bias is part of the model, not removed here)
float64 range
# m^2; 0 means "use the smallest variance roboloc allows"
float64 variance
