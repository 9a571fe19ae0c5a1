"""Network-level traffic analysis from the swarm's output: global trajectories, OD, plots."""
