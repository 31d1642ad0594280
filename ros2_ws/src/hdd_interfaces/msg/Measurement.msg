# Head position measurement of sample k: plant -> controller, NN (and recorder).
# header.stamp = t_k (hdd_common.stamps); header.frame_id = '' for a sample,
# 'hello/<run id>' for a start-handshake probe (stamp sec = -1, nanosec = probe number).
std_msgs/Header header
float64 y_um  # measured head position y(k), um
float64 d_um  # demand (track centre) d(k), um
