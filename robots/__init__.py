"""Robot models (PR2, Fetch), kinematics, the batched reachability engine and the simulated robot."""
