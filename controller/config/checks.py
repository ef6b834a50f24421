"""Checks of values that a library would reject only later: Zenoh key expressions and endpoints
(the CAN bus load is the driver's own, :mod:`drivers.busload`). Pure functions: text or numbers in, the
problem (or None) out, so the pydantic models can name the field before anything starts.
"""

from __future__ import annotations

import ipaddress
import re

#: characters that make a key expression a pattern (or are reserved) in Zenoh
_KEY_RESERVED = set("*$?#")
_HOSTNAME = re.compile(
    r"^(?=.{1,253}$)[A-Za-z0-9]([A-Za-z0-9-]{0,61}[A-Za-z0-9])?(\.[A-Za-z0-9]([A-Za-z0-9-]{0,61}"
    r"[A-Za-z0-9])?)*$"
)
#: Zenoh link protocols with a ``host:port`` address
_IP_PROTOCOLS = {"tcp", "udp", "tls", "quic", "ws"}
_OTHER_PROTOCOLS = {"unixsock-stream", "unixpipe", "serial", "vsock"}


def key_problem(key: str, *, single_chunk: bool = False) -> str | None:
    """Why ``key`` is not a concrete Zenoh key expression (one a publisher may use), or None.

    Chunks are separated by ``/``; none may be empty (``a//b``, a leading or trailing ``/``) or
    hold a wildcard or reserved character (``* $ ? #``) or whitespace.
    """
    if not key:
        return "empty key"
    if single_chunk and "/" in key:
        return f"{key!r}: one chunk expected (no '/')"
    for chunk in key.split("/"):
        if not chunk:
            return f"{key!r}: empty chunk (a leading, trailing or double '/')"
        bad = sorted({c for c in chunk if c in _KEY_RESERVED or c.isspace()})
        if bad:
            return f"{key!r}: {''.join(bad)!r} is not allowed in a published key (wildcards and reserved characters)"
    return None


def endpoint_problem(endpoint: str) -> str | None:
    """Why ``endpoint`` is not a Zenoh locator ``proto/address`` Zenoh accepts, or None.

    ``tcp|udp|tls|quic|ws`` need ``host:port`` with an IPv4 address, ``[IPv6]`` or a host name and
    a port 0..65535; metadata after ``?`` or ``#`` is passed through.
    """
    if "/" not in endpoint:
        return f"{endpoint!r}: expected proto/address, e.g. tcp/127.0.0.1:7447"
    proto, rest = endpoint.split("/", 1)
    address = re.split(r"[?#]", rest, maxsplit=1)[0]
    if proto in _OTHER_PROTOCOLS:
        return None if address else f"{endpoint!r}: empty address"
    if proto not in _IP_PROTOCOLS:
        return f"{endpoint!r}: unknown protocol {proto!r} (one of {sorted(_IP_PROTOCOLS | _OTHER_PROTOCOLS)})"
    host, sep, port = address.rpartition(":")
    if not sep or not port.isdigit() or not 0 <= int(port) <= 65535:
        return f"{endpoint!r}: expected host:port with a port 0..65535"
    if host.startswith("[") and host.endswith("]"):
        try:
            ipaddress.IPv6Address(host[1:-1])
        except ValueError:
            return f"{endpoint!r}: {host} is not an IPv6 address"
        return None
    try:
        ipaddress.IPv4Address(host)
        return None
    except ValueError:
        pass
    if not _HOSTNAME.match(host) or host.replace(".", "").isdigit():
        return f"{endpoint!r}: {host!r} is neither an IP address nor a host name"
    return None
