"""labdrone.drone.sim."""
