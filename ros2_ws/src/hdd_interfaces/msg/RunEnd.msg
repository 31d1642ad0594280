# Plant -> every node: the run is over (reliable, transient local).
std_msgs/Header header  # stamp = t_(n-1), the last sample
string run_id           # the run that ended
uint64 samples          # number of samples n of the run
