"""labdrone.telemetry."""
