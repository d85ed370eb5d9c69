"""ArDroneLink options, their validation and the environment override; the client's time stamps."""

import pytest

from labdrone.drone.ardrone2 import ArDroneClient, ArDroneLink
from labdrone.drone.ardrone2.link import DEFAULT_NAVDATA_DELAY_S, DEFAULT_VIDEO_DELAY_S
from labdrone.drone.interface import Drone
from labdrone.lab import default_lab_path, load_lab


def test_defaults_are_the_drone_address_and_ports():
    """192.168.1.1, AT 5556, navdata 5554, video 5555, 30 ms AT period, full (200 Hz) navdata."""
    link = ArDroneLink()
    assert (link.host, link.at_port, link.navdata_port, link.video_port) == ("192.168.1.1", 5556, 5554, 5555)
    assert link.at_period_s == 0.03 and not link.navdata_demo


def test_environment_moves_host_and_ports():
    """LABDRONE_ARDRONE_HOST / _PORT_BASE: navdata = base, video = base + 1, AT = base + 2."""
    link = ArDroneLink.from_environment({"LABDRONE_ARDRONE_HOST": "127.0.0.1", "LABDRONE_ARDRONE_PORT_BASE": "15554"})
    assert (link.host, link.navdata_port, link.video_port, link.at_port) == ("127.0.0.1", 15554, 15555, 15556)
    assert ArDroneLink.from_environment({}) == ArDroneLink()
    with pytest.raises(ValueError, match="LABDRONE_ARDRONE_PORT_BASE"):
        ArDroneLink.from_environment({"LABDRONE_ARDRONE_PORT_BASE": "abc"})


@pytest.mark.parametrize("field, value", [
    ("at_port", 0), ("video_port", 70000), ("local_navdata_port", -1), ("at_period_s", 0.0),
    ("ack_timeout_s", float("nan")), ("navdata_delay_s", -0.01), ("config_retries", -1),
])
def test_bad_link_options_raise_naming_the_field(field, value):
    """Every option is checked at construction; the message names it."""
    with pytest.raises(ValueError, match=field):
        ArDroneLink(**{field: value})


class _FixedClock:
    def __init__(self, t):
        self.t = t

    def now(self):
        return self.t


@pytest.mark.network
def test_delays_come_from_the_link_then_the_lab_then_the_defaults():
    """t_capture = arrival - delay: explicit link delays win, else the lab's [sim] ones, else 40/75 ms."""
    lab = load_lab(default_lab_path())
    quiet = ArDroneLink(host="127.0.0.1", at_port=9, navdata_port=9, video=False)  # discard port: no drone
    clients = [ArDroneClient(clock=_FixedClock(0.0), link=quiet),
               ArDroneClient(clock=_FixedClock(0.0), lab=lab, link=quiet),
               ArDroneClient(clock=_FixedClock(0.0), lab=lab, link=ArDroneLink(
                   host="127.0.0.1", at_port=9, navdata_port=9, video=False, navdata_delay_s=0.01, video_delay_s=0.02))]
    try:
        assert all(isinstance(c, Drone) for c in clients)
        assert (clients[0].navdata_delay_s, clients[0].video_delay_s) == (DEFAULT_NAVDATA_DELAY_S, DEFAULT_VIDEO_DELAY_S)
        assert (clients[1].navdata_delay_s, clients[1].video_delay_s) == (lab.sim.navdata.delay_s, lab.sim.video.delay_s)
        assert (clients[2].navdata_delay_s, clients[2].video_delay_s) == (0.01, 0.02)
    finally:
        for c in clients:
            c.close()
