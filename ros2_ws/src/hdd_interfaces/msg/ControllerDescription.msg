# What the linear controller runs, announced once it has joined a run (reliable, transient
# local).
std_msgs/Header header
string run_id              # the run the controller joined
string kind                # 'pid' (eq. (13)) or 'section6' (the 10th-order controller)
float64 ts_s               # sample period, s
float64 kp_v_per_um        # PID gains (NaN for kind 'section6')
float64 kd_v_s_per_um
float64 ki_v_per_um_s
float64 n_filter
float64[] sos              # C(z) as second-order sections, rows [b0 b1 b2 1 a1 a2] flattened
string params_json         # every parameter of the controller, JSON
