"""labdrone.drone.ardrone2: the real Parrot AR.Drone 2.0 driver and its loopback emulator.

- `ArDroneClient` (client.py): the `labdrone.drone.interface.Drone` over the wire protocol; its
  address and options in `ArDroneLink`, its counters in `LinkStats`.
- at.py: AT commands (encoding with sequence numbers, float-as-int, packing, parsing).
- navdata.py: navdata packets (parser, SI/z-up conversion, builder).
- video.py: PaVE framing and H.264 decode/encode (PyAV).
- `ArDroneEmulator` (emulator.py): the protocol in front of the simulator, for tests and dry runs
  (``python -m labdrone.drone.ardrone2.emulator --port-base N``).

The AR.Drone's own units and FRD signs are converted in this package and nowhere else.
"""

from .at import AtEncoder, ConfigIds, float_to_int, int_to_float
from .client import ArDroneClient, ArDroneLink, LinkStats
from .errors import ProtocolError

__all__ = [
    "ArDroneClient",
    "ArDroneLink",
    "LinkStats",
    "ArDroneEmulator",
    "EmulatorPorts",
    "EmulatorSnapshot",
    "ProtocolError",
    "AtEncoder",
    "ConfigIds",
    "float_to_int",
    "int_to_float",
]

_EMULATOR_NAMES = ("ArDroneEmulator", "EmulatorPorts", "EmulatorSnapshot")


def __getattr__(name: str) -> object:
    # The emulator is imported on first use: the driver does not need the simulator, and
    # ``python -m labdrone.drone.ardrone2.emulator`` must not find it imported already.
    if name in _EMULATOR_NAMES:
        from . import emulator

        return getattr(emulator, name)
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")
