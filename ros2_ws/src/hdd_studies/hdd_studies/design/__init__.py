"""Design tools beyond the paper: the Theorem 1 certificate, stability and performance maps of
the NN add-on. Pure modules, no ROS.
"""
