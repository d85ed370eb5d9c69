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


@pytest.mark.parametrize("text, expected", [
    ("sim", ("sim", None)),
    ("stub", ("stub", None)),
    ("ardrone", ("ardrone", None)),
    ("ardrone:127.0.0.1", ("ardrone", "127.0.0.1")),
    ("ardrone:192.168.1.1", ("ardrone", "192.168.1.1")),
    ("ardrone:ardrone2-lab.local", ("ardrone", "ardrone2-lab.local")),
])
def test_drone_option_splits_name_and_host(text, expected):
    """``--drone NAME`` or ``--drone ardrone:HOST`` (the syntax ``labdrone check`` reads too)."""
    from labdrone.executive.session import split_drone

    assert split_drone(text) == expected


@pytest.mark.parametrize("value, message", [
    ("ardrone:", "HOST: expected an IPv4 address or a host name; got ''"),
    ("ardrone:bad host", "got 'bad host'"),
    ("ardrone:300.1.1.1", "expected an IPv4 address (four numbers 0..255) or a host name; got '300.1.1.1'"),
    ("ardrone:::1", "expected an IPv4 address (the drone's link is IPv4); got '::1'"),
    ("sim:127.0.0.1", "only the ardrone drone takes a host"),
    ("bebop", "unknown drone 'bebop'; choose one of stub, sim, ardrone"),
])
def test_bad_drone_option_is_an_option_error(value, message, capsys):
    """A malformed ``--drone`` is refused by the option parser (exit 2) with what was expected."""
    status = main(["run", "trees/demo.xml", "--quiet", "--drone", value])
    err = capsys.readouterr().err
    assert status == 2
    assert "argument --drone" in err and message in err


def test_unresolvable_drone_host_exits_2_before_any_tick(monkeypatch, capsys):
    """A host name that does not resolve: exit 2, the message names the host; nothing flies.

    The resolver is replaced for that one name, so the test does not depend on the machine's DNS."""
    import socket

    real = socket.getaddrinfo

    def getaddrinfo(host, *args, **kwargs):
        if host == "no-such-drone.invalid":
            raise socket.gaierror(socket.EAI_NONAME, "Name or service not known")
        return real(host, *args, **kwargs)

    monkeypatch.setattr(socket, "getaddrinfo", getaddrinfo)
    status = main(["run", "trees/demo.xml", "--quiet", "--drone", "ardrone:no-such-drone.invalid"])
    err = capsys.readouterr()
    assert status == 2
    assert "labdrone run: ardrone: cannot resolve host 'no-such-drone.invalid'" in err.err
    assert "ticks" not in err.out


def test_bad_drone_host_in_the_environment_names_the_variable(monkeypatch, capsys):
    """Without ``:HOST`` the address comes from LABDRONE_ARDRONE_HOST: a malformed one exits 2 naming it."""
    monkeypatch.setenv("LABDRONE_ARDRONE_HOST", "drone one")
    status = main(["run", "trees/demo.xml", "--quiet", "--drone", "ardrone"])
    assert status == 2
    assert "LABDRONE_ARDRONE_HOST: expected an IPv4 address or a host name" in capsys.readouterr().err
