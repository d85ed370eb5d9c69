"""The ``[web]`` section of the lab description: the page the student watches and commands from.

`labdrone run TREE --web [HOST:]PORT` serves the live page (`labdrone.executive.web`). The lab
says where it may listen and how access is granted (thesis §1.4.4: one student controls at a
time, first come first served, the others watch and see their place in the queue):

```toml
[web]
host = "127.0.0.1"               # loopback unless the lab opens the page to its network
port = 8080
secret_env = "LABDRONE_WEB_SECRET" # where the lab server's token secret is (default this name)
# secret = "..."                 # or the secret itself (>= 16 characters; prefer the environment)
control_timeout_s = 300.0        # longest a student keeps control while another one waits
max_watchers = 50                # page connections served at once; more are refused
```

Session tokens are HMAC-SHA256 of the student id, role and expiry with that secret
(`labdrone.executive.web.tokens`); the lab server mints them, the executive only checks them.
"""

from __future__ import annotations

import ipaddress
from dataclasses import dataclass

from labdrone.config_reader import TableReader

__all__ = ["WebConfig", "parse_web", "MIN_SECRET_CHARS"]

MIN_SECRET_CHARS = 16


@dataclass(frozen=True)
class WebConfig:
    """What the lab says about the web page (``[web]``).

    Attributes
    ----------
    host : str
        Address to listen on; a loopback address unless the lab opens the page.
    port : int
        TCP port (``--web PORT`` overrides it).
    secret : str or None
        The token secret written in the lab file (None: read ``secret_env``).
    secret_env : str
        Environment variable holding the token secret.
    control_timeout_s : float
        Longest time (s) one student keeps control while another waits in the queue.
    max_watchers : int
        Page connections (WebSockets) served at once; more are refused with a message.
    """

    host: str = "127.0.0.1"
    port: int = 8080
    secret: str | None = None
    secret_env: str = "LABDRONE_WEB_SECRET"
    control_timeout_s: float = 300.0
    max_watchers: int = 50

    @property
    def loopback(self) -> bool:
        """Whether ``host`` is a loopback address (``localhost`` counts as one)."""
        return is_loopback(self.host)


def is_loopback(host: str) -> bool:
    """Whether ``host`` names a loopback address: ``localhost`` or a 127.0.0.0/8 or ::1 literal."""
    if host == "localhost":
        return True
    try:
        return ipaddress.ip_address(host).is_loopback
    except ValueError:
        return False


def parse_web(r: TableReader) -> WebConfig:
    """The ``[web]`` table (empty: the defaults); errors name the file, key, expected, got."""
    d = WebConfig()
    host = r.str("host", d.host)
    if host != "localhost":
        try:
            ipaddress.ip_address(host)
        except ValueError:
            raise r.error("host", "an IP address such as '127.0.0.1' (or 'localhost')", host) from None
    secret = None
    if r.has("secret"):
        secret = r.str("secret")
        if len(secret) < MIN_SECRET_CHARS:
            raise r.error("secret", f"at least {MIN_SECRET_CHARS} characters", f"{len(secret)} characters")
    env = r.str("secret_env", d.secret_env)
    if not env.replace("_", "").isalnum():
        raise r.error("secret_env", "an environment variable name (letters, digits, _)", env)
    web = WebConfig(host=host, port=r.int("port", d.port, lo=1, hi=65535), secret=secret, secret_env=env,
                    control_timeout_s=r.float("control_timeout_s", d.control_timeout_s, lo=1.0, hi=86400.0),
                    max_watchers=r.int("max_watchers", d.max_watchers, lo=1, hi=1000))
    r.finish()
    return web
