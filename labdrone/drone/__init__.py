"""labdrone.drone."""
