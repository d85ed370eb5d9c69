"""LabDrone: a behaviour-tree mission executive for the AR.Drone 2.0 of a remote electronics lab."""

__version__ = "0.1.0"
