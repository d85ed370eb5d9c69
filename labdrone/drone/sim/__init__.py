"""labdrone.drone.sim: the simulated AR.Drone 2.0 in a remote-lab room.

`Renderer` draws the cameras' images from the lab description and gives the true homographies of
its planes; `Scene` holds the planes.
"""

from .config import SimConfig, parse_sim_config
from .render import Renderer
from .world import Plane, Scene

__all__ = ["Renderer", "Scene", "Plane", "SimConfig", "parse_sim_config"]
