"""labdrone.executive."""
