"""The Meshcat server on loopback: :func:`open_meshcat` and :func:`is_loopback_host`."""
from __future__ import annotations

import ipaddress
import sys

_LOOPBACK_NAMES = frozenset({"localhost"})  # RFC 6761: always loopback


def is_loopback_host(host: str) -> bool:
    """True for a loopback address (127.0.0.0/8, ::1) or a name that always means one ("localhost").

    Other names are not resolved (no DNS at run time) and count as not loopback, and so do Drake's
    "*" and "" (every interface).
    """
    h = str(host).strip()
    if h.startswith("[") and h.endswith("]"):
        h = h[1:-1]
    if h.lower() in _LOOPBACK_NAMES:
        return True
    try:
        return ipaddress.ip_address(h).is_loopback
    except ValueError:
        return False


def open_meshcat(host: str = "127.0.0.1", port: int | None = None):
    """A ``pydrake.geometry.Meshcat`` server listening on ``host`` (loopback by default) and ``port``.

    Drake's own default (``Meshcat()``) listens on every interface; this one does only when asked:
    a ``host`` that is not a loopback address (e.g. "0.0.0.0", "*", a LAN address) prints a warning
    to stderr, since anyone who reaches the machine can then open the viewer and use its controls.
    ``port``: None takes the first free port from 7000, 0 an ephemeral one (Drake's rules).
    """
    from pydrake.geometry import Meshcat, MeshcatParams

    params = MeshcatParams()
    params.host = str(host)
    params.port = None if port is None else int(port)
    meshcat = Meshcat(params)
    if not is_loopback_host(host):
        print(f"warning: Meshcat listens on host {host!r} (port {meshcat.port()}), not on loopback: the viewer "
              f"is reachable from the network by anyone who can reach this machine (use host 127.0.0.1 "
              f"and an SSH tunnel to view it from elsewhere)", file=sys.stderr, flush=True)
    return meshcat
