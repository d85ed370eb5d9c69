"""The lab's [web] table: defaults, values, refusals naming the key."""

from __future__ import annotations

from pathlib import Path

import pytest

from labdrone.config_reader import LabConfigError, TableReader
from labdrone.executive.web.live import WebUnavailable, listen_address, parse_web_address
from labdrone.lab import default_lab_path, load_lab
from labdrone.lab.web import WebConfig, parse_web

FILE = Path("lab.toml")


def test_defaults_listen_on_loopback_and_the_shipped_lab_loads():
    """No [web]: loopback, port 8080, the LABDRONE_WEB_SECRET variable, 300 s, 50 viewers."""
    assert load_lab(default_lab_path()).web == WebConfig()
    assert WebConfig().loopback and not WebConfig(host="192.168.1.2").loopback


def test_values_and_refusals_name_the_key():
    """Every key is read and checked; unknown keys and bad values are refused with the dotted key."""
    web = parse_web(TableReader({"host": "0.0.0.0", "port": 9000, "secret": "s" * 20, "control_timeout_s": 90,
                                 "max_watchers": 5}, file=FILE, path="web"))
    assert (web.host, web.port, web.secret, web.control_timeout_s, web.max_watchers) == ("0.0.0.0", 9000, "s" * 20,
                                                                                       90.0, 5)
    for table, key in (({"host": "lab.example"}, "web.host"), ({"port": 0}, "web.port"),
                       ({"secret": "short"}, "web.secret"), ({"secret_env": "A B"}, "web.secret_env"),
                       ({"control_timeout_s": 0}, "web.control_timeout_s"), ({"colour": 1}, "web.colour")):
        with pytest.raises(LabConfigError, match=key.replace(".", r"\.")):
            parse_web(TableReader(table, file=FILE, path="web"))


def test_listen_address_keeps_the_page_on_loopback_unless_the_lab_opens_it():
    """--web PORT uses the lab's host; a non-loopback HOST needs the lab's [web] host to be it."""
    assert parse_web_address("8080") == (None, 8080)
    assert parse_web_address("[::1]:0") == ("::1", 0)
    for bad in ("http", "1:2:x", ":80", "70000"):
        with pytest.raises(ValueError, match="--web"):
            parse_web_address(bad)
    assert listen_address("9000", WebConfig()) == ("127.0.0.1", 9000)
    assert listen_address("127.0.0.5:9000", WebConfig()) == ("127.0.0.5", 9000)
    with pytest.raises(WebUnavailable, match="not a loopback address"):
        listen_address("10.0.0.7:9000", WebConfig())
    assert listen_address("10.0.0.7:9000", WebConfig(host="10.0.0.7")) == ("10.0.0.7", 9000)
