# What the simulated plant knows and a real drive would not: plant -> recorder, tools.
# header.stamp = t_k; published once step k has been integrated.
std_msgs/Header header
float64 pivot_um             # pivot position y_bar(t_k), um
float64 pivot_velocity_um_s  # pivot velocity dy_bar/dt(t_k), um/s
float64 f_true_v             # true bias and friction f_V, mean over [t_k, t_k+1), V
