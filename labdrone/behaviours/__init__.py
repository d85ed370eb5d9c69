"""labdrone.behaviours."""
