"""Drone types validate at the boundary."""

import math

import pytest

from labdrone.drone.types import Command, ControlState, StateBit


@pytest.mark.parametrize("bad", [1.5, -1.01, math.nan, math.inf])
def test_command_rejects_out_of_range(bad):
    """A command component outside [-1, 1] or not finite is refused with its name."""
    with pytest.raises(ValueError, match="Command.pitch"):
        Command(pitch=bad)


def test_state_bits_match_protocol_positions():
    """State bits sit where ARDroneLib's config.h puts them."""
    assert StateBit.FLYING == 1
    assert StateBit.LOW_BATTERY == 1 << 15
    assert StateBit.COM_WATCHDOG == 1 << 30
    assert StateBit.EMERGENCY == 1 << 31
    assert ControlState(4) is ControlState.HOVERING and ControlState.HOVERING.airborne
    assert not ControlState.LANDED.airborne
