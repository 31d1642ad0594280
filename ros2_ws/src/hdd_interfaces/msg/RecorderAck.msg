# Recorder -> plant: header.stamp = t_k once every per-sample message of sample k is in the
# bag (docs/recording.md says how durable that is); header.frame_id = 'hello/<run id>' for
# the answer to the plant's start-handshake probe.
std_msgs/Header header
