"""One command source at a time: the lease (pure; time is an argument).

A source acquires the lease (a random token, a holder name, a time to live), renews it by any
command that carries the token (or ``lease renew``) and releases it. While it is held, every
other source's commands are refused (but ``stop`` and ``quick-stop``, which anyone may send). A
lease that is not renewed expires; the daemon then stops a motion the holder started (ramp and
hold): a vanished operator cannot leave a half-commanded motion. A deliberate ``release`` hands
the motion to the daemon instead (a ``run`` then goes on to its end).
"""

from __future__ import annotations

import secrets
from dataclasses import dataclass


@dataclass
class Lease:
    holder: str
    token: str
    ttl_s: float
    expires: float  #: monotonic time [s]

    def remaining(self, now: float) -> float:
        return max(0.0, self.expires - now)


class LeaseError(Exception):
    """The command's lease is missing, someone else's, or expired (the message says which)."""


class Leases:
    """The one lease of the daemon."""

    def __init__(self, default_ttl_s: float, max_ttl_s: float) -> None:
        self.default_ttl_s = default_ttl_s
        self.max_ttl_s = max_ttl_s
        self.current: Lease | None = None
        self.expired_count = 0  #: leases that ran out (their holder vanished)

    def held(self, now: float) -> Lease | None:
        """The live lease, or None (an expired one is dropped here and returned by :meth:`expire`)."""
        lease = self.current
        if lease is not None and now >= lease.expires:
            return None
        return lease

    def expire(self, now: float) -> Lease | None:
        """Drops the lease if it ran out and returns it (the daemon then stops its motion)."""
        lease = self.current
        if lease is not None and now >= lease.expires:
            self.current = None
            self.expired_count += 1
            return lease
        return None

    def acquire(self, holder: str, now: float, ttl_s: float | None = None) -> Lease:
        """A new lease for ``holder``; LeaseError if another source holds a live one. Acquiring
        again with the same holder name while it holds it replaces its lease."""
        ttl = self._ttl(ttl_s)
        live = self.held(now)
        if live is not None and live.holder != holder:
            raise LeaseError(f"the lease is held by {live.holder!r} for {live.remaining(now):.1f} s more")
        self.expire(now)
        self.current = Lease(holder=holder or "anonymous", token=secrets.token_hex(8), ttl_s=ttl, expires=now + ttl)
        return self.current

    def check(self, token: str | None, now: float) -> Lease:
        """The live lease whose token is ``token`` (renewed); LeaseError otherwise."""
        live = self.held(now)
        if live is None:
            raise LeaseError("no lease: acquire it first (lease acquire)")
        if token is None or not secrets.compare_digest(token, live.token):
            raise LeaseError(f"the lease is held by {live.holder!r} for {live.remaining(now):.1f} s more")
        live.expires = now + live.ttl_s
        return live

    def renew(self, token: str | None, now: float, ttl_s: float | None = None) -> Lease:
        lease = self.check(token, now)
        if ttl_s is not None:
            lease.ttl_s = self._ttl(ttl_s)
        lease.expires = now + lease.ttl_s
        return lease

    def release(self, token: str | None, now: float) -> Lease:
        lease = self.check(token, now)
        self.current = None
        return lease

    def _ttl(self, ttl_s: float | None) -> float:
        ttl = self.default_ttl_s if ttl_s is None else float(ttl_s)
        if not 0.0 < ttl <= self.max_ttl_s:
            raise LeaseError(f"ttl_s {ttl:g} s outside (0, commands.lease_max_s = {self.max_ttl_s:g}]")
        return ttl
