"""`labdrone run` refuses an instrument the lab does not have before anything flies."""

from __future__ import annotations

import pytest

from labdrone.executive.cli import main


@pytest.mark.parametrize("option", [["--instrument", "toaster"], ["--set", "instrument=toaster"]])
def test_unknown_instrument_is_refused_before_take_off(option, capsys):
    """Exit 2, the message names the bad instrument and the lab's instruments; no tick is run."""
    status = main(["run", "trees/inspect_instrument.xml", "--quiet", *option])
    err = capsys.readouterr()
    assert status == 2
    assert "'toaster'" in err.err and "oscilloscope, multimeter, signal_generator" in err.err
    assert "ticks" not in err.out  # the runner never started
