# What the plant runs, announced before step 0 (reliable, transient local).
std_msgs/Header header     # stamp = 0 (simulated time before the run)
string run_id              # UUID of the run, chosen by the plant
string plant_model         # 'peng' (Section 5) or 'spinstand' (Section 6)
float64 ts_s               # sample period, s
uint64 n_samples           # number of samples of the run
bool use_nn                # the NN add-on is a required peer
bool wait_for_recorder     # a recorder is a required peer
string scenario_json       # every field of the scenario dataclass, JSON
string plant_params_json   # every field of the plant's parameter dataclass, JSON
