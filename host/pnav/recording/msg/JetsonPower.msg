# The Jetson's own rails (tegrastats or INA3221 hwmon), mW per rail name.
std_msgs/Header header
string source
string[] rails
float32[] power_mw
float32[] average_mw
