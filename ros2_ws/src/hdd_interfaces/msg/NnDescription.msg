# What the adaptive RBF add-on runs, announced once it has joined a run (reliable, transient
# local): its whole RbfConfig.
std_msgs/Header header
string run_id              # the run the NN joined
string name                # configuration name
float64 ts_s               # sample period the configuration is tuned for, s (NaN: any)
float64[] centers_y_um     # c_y,i, um
float64[] centers_dy_um    # c_dy,i, um
float64[] widths_y_um      # sigma_y,i, um
float64[] widths_dy_um     # sigma_dy,i, um
float64[] gamma            # Gamma_ii, V/um per sample
float64 sigma              # forgetting factor per sample
string law                 # weight-law direction
string config_json         # every RbfConfig field, JSON (exact round trip)
