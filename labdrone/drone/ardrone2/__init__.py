"""labdrone.drone.ardrone2: the real Parrot AR.Drone 2.0 driver and its loopback emulator.

- `ArDroneClient` (client.py): the `labdrone.drone.interface.Drone` over the wire protocol; its
  address and options in `ArDroneLink`, its counters in `LinkStats` (link.py).
- at.py: AT commands (encoding with sequence numbers, float-as-int, packing, parsing).
- navdata.py: navdata packets (parser, layout-remembering `navdata.NavdataParser`, SI/z-up
  conversion, builder); navdata_options.py: the layout, names and units of every option.
- video.py: PaVE framing (checked against the payload: annexb.py) and H.264 decode/encode (PyAV).
- capture.py: captured traffic read back (pcap/pcapng through dpkt, raw files); decode.py: JSON-
  ready reports of it (``labdrone navdata`` / ``labdrone video``).
- `ArDroneEmulator` (emulator.py): the protocol in front of the simulator, for tests and dry runs
  (``python -m labdrone.drone.ardrone2.emulator --port-base N``); ftp_responder.py: its TCP 5551.

The AR.Drone's own units and FRD signs are converted in this package and nowhere else.
"""

from .at import AtEncoder, ConfigIds, float_to_int, int_to_float
from .client import ArDroneClient
from .errors import CaptureError, ProtocolError
from .link import ArDroneLink, LinkStats

__all__ = [
    "ArDroneClient",
    "ArDroneLink",
    "LinkStats",
    "ArDroneEmulator",
    "EmulatorPorts",
    "EmulatorSnapshot",
    "ProtocolError",
    "CaptureError",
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
