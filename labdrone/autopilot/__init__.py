"""labdrone.autopilot."""
