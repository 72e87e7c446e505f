# The detector's people in one camera image, in the map frame: centre (m) and radius (m) each.
std_msgs/Header header
float32[] x_m
float32[] y_m
float32[] radius_m
