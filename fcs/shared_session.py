"""One Zenoh session for the nodes of one heli-fcs process, with in-process delivery among them.

When a process serves several vehicles (:mod:`fcs.host`), their neighbour links share one
session. A sample one of them publishes goes out through Zenoh to the rest of the fleet
(``allowed_destination = REMOTE``), and is handed directly to the links of the same process
that subscribe to its key (:meth:`SharedSession.deliver`, in the publishing thread, with the
sample the publisher encoded: nothing is decoded again in the same process). Their
Zenoh subscribers take only remote samples (``allowed_origin = REMOTE``), so nothing arrives
twice. In-process delivery skips the hop through a Zenoh thread and the hand-over of
Python's interpreter lock to it: under the ``same`` neighbour rule each outer tick's wait
for a co-hosted neighbour went from 670-1090 us to 6-10 us (docs/performance.md).

Access control gives every vehicle its own credentials and keys, so a fleet with
``[zenoh.security]`` does not share sessions (:func:`open_shared_session` returns None).
"""

from __future__ import annotations

from collections.abc import Callable
from typing import TYPE_CHECKING

import zenoh

if TYPE_CHECKING:
    from fcs.state_codec import StateSample
    from heliform.fleet import Fleet

#: A local subscriber: ``callback(payload, sample)``, the bytes as published and their sample.
LocalCallback = Callable[[bytes, "StateSample"], None]

__all__ = ["SharedSession", "open_shared_session"]


class SharedSession:
    """A Zenoh session and the in-process subscribers of the links that share it.

    Parameters
    ----------
    session : zenoh.Session
        An open session (closed by :meth:`close`).
    """

    def __init__(self, session: zenoh.Session) -> None:
        self.session = session
        self._local: dict[str, list[LocalCallback]] = {}

    def subscribe_local(self, key: str, callback: LocalCallback) -> None:
        """Call ``callback(payload, sample)`` for every sample a link of this process publishes on ``key``."""
        self._local.setdefault(key, []).append(callback)

    def unsubscribe_local(self, key: str, callback: LocalCallback) -> None:
        """Undo :meth:`subscribe_local` (a link that closes)."""
        callbacks = self._local.get(key, [])
        if callback in callbacks:
            callbacks.remove(callback)

    def deliver(self, key: str, payload: bytes, sample: StateSample) -> None:
        """Hand ``payload``, just published on ``key``, and its ``sample`` (what decoding it gives:
        read-only fields) to this process's subscribers of it."""
        for callback in self._local.get(key, ()):
            callback(payload, sample)

    def close(self) -> None:
        self.session.close()


def open_shared_session(fleet: Fleet, connect_timeout_s: float = 5.0) -> SharedSession | None:
    """A client session on the fleet's routers for the nodes of one process to share.

    None when the fleet has ``[zenoh.security]``: every vehicle then presents its own
    credentials, and access control allows each only its own keys, so each keeps a session
    of its own.
    """
    from heliform.zenoh_config import zenoh_config

    if fleet.zenoh_security is not None:
        return None
    config = zenoh_config("client", connect=fleet.zenoh_connect, connect_timeout_s=connect_timeout_s)
    return SharedSession(zenoh.open(config))
