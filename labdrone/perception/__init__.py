"""labdrone.perception."""
