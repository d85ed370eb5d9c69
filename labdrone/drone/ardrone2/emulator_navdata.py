"""The emulated firmware's navdata packets: which options a packet holds and what is in them.

`compose_packet` turns one of the simulator's `NavdataSample` s into the datagram the AR.Drone
2.0 firmware (2.4.8) would send: a bootstrap packet (header and checksum only) until the client
has set ``general:navdata_demo``; else the options of ``general:navdata_options`` (by default
demo + time in demo mode, demo + time + phys-measures in full mode), in ascending tag order as
the firmware sends them. Demo, time, phys-measures and the altitude option's vision/raw
altitudes carry the sample; every other option asked for is sent zero-filled with its real size,
so a client walking the option list sees the real layout. The state word is the emulator's
(`ArDroneEmulator` adds the link bits it owns).
"""

from __future__ import annotations

import functools

from labdrone.drone.types import NavdataSample, StateBit

from . import navdata, navdata_options

__all__ = ["FULL_OPTIONS", "DEMO_OPTIONS", "TAG_ALTITUDE", "compose_packet"]

FULL_OPTIONS = (1 << navdata.TAG_DEMO) | (1 << navdata.TAG_TIME) | (1 << navdata.TAG_PHYS_MEASURES)
"""Options of full navdata when the client names none."""

DEMO_OPTIONS = (1 << navdata.TAG_DEMO) | (1 << navdata.TAG_TIME)
"""Options of demo navdata when the client names none."""

TAG_ALTITUDE = 10
"""The altitude option (vision and raw altitudes, mm)."""

_TAGS = range(navdata_options.FULL_MASK.bit_length())


@functools.cache
def _zero_option(tag: int) -> bytes:
    return navdata_options.encode_option(tag)


def compose_packet(s: NavdataSample, *, seq: int, state: int, demo: bool | None, options_mask: int | None,
                   num_frames: int) -> bytes:
    """The navdata datagram of sample ``s``.

    Parameters
    ----------
    s : NavdataSample
        The simulator's sample (SI, z-up; converted to the wire's units and signs here).
    seq : int
        Packet sequence number.
    state : int
        The 32-bit state word to send.
    demo : bool or None
        None: bootstrap (no option); True demo, False full navdata.
    options_mask : int or None
        ``general:navdata_options`` as configured; None: `DEMO_OPTIONS` / `FULL_OPTIONS`.
    num_frames : int
        Video frames sent so far (the demo option's ``num_frames``).
    """
    if demo is None:
        return navdata.build_packet(state=state, seq=seq)
    mask = options_mask if options_mask is not None else (DEMO_OPTIONS if demo else FULL_OPTIONS)
    options = []
    for tag in _TAGS:
        if not mask & (1 << tag):
            continue
        if tag == navdata.TAG_DEMO:
            minor = 6 if not s.state & StateBit.VISION and s.control_state.airborne else 0  # 6: no vision
            d = navdata.demo_option_from_sample(s, minor=minor, num_frames=num_frames)
            options.append(navdata.demo_option(d))
        elif tag == navdata.TAG_TIME:
            options.append(navdata.time_option(max(s.t_capture, 0.0)))
        elif tag == navdata.TAG_PHYS_MEASURES:
            options.append(navdata.phys_measures_option(ax=s.ax, ay=s.ay, az=s.az))
        elif tag == TAG_ALTITUDE:
            mm = int(round(s.altitude * 1e3))
            options.append(navdata_options.encode_option(tag, {"altitude_vision": mm, "altitude_raw": mm}))
        else:
            options.append(_zero_option(tag))
    return navdata.build_packet(state=state, seq=seq, vision=int(s.state & StateBit.VISION != 0),
                                options=tuple(options))
