"""labdrone.estimation."""
