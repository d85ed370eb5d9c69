"""labdrone.drone.ardrone2."""
