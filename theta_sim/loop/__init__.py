"""The real-time THETA loop: frame sources (webcams, recorded videos, the simulated rig), smoothing, and the loop
that turns camera triplets into commands for any Hand backend (theta_sim.loop.teleop)."""
