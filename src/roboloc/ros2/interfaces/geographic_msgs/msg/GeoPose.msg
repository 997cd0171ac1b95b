# A geographic position with an orientation (east-north-up).
geographic_msgs/GeoPoint position
geometry_msgs/Quaternion orientation
