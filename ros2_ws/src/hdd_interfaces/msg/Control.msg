# A control signal of sample k: u_L (controller -> plant) or u_NL (NN -> plant).
# header.stamp = t_k of the measurement it answers; header.frame_id = '' for a sample,
# 'hello/<run id>' for an answer to the plant's start-handshake probe.
std_msgs/Header header
float64 u_v  # control u(k), V (the controller's units)
