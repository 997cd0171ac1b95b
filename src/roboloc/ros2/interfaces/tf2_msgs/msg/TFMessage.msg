# A batch of transforms, as broadcast on /tf and /tf_static.
geometry_msgs/TransformStamped[] transforms
