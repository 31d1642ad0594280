# The adaptive RBF add-on's state at sample k: NN -> plant (optional), recorder.
# header.stamp = t_k; header.frame_id as in Control.
std_msgs/Header header
float64 f_hat_v      # estimate f_hat(k) = w(k)'s(Phi_k) of the matched disturbance, V
float64[] weights_v  # w(k), the weights that produced u_NL(k) = -f_hat(k), V (one per node)
