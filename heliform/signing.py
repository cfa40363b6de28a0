"""MAVLink 2 message signing for a fleet: the key file, and parsers that verify it.

A fleet with ``[gcs] signing_key_file`` set accepts commands from ground stations only when they
are signed with that key (MAVLink 2 signing: a SHA-256 of the key and the frame, truncated to 48
bits, with a 48-bit timestamp in units of 10 µs since 2015-01-01 UTC). Unsigned frames, frames
signed with another key, and replays (a timestamp not newer than the last one of the same
stream, or a new stream more than a minute behind the vehicle's clock) are dropped and counted.

The verifier's clock and the last timestamp of every stream it accepted are kept in a state file
(:func:`save_signing_state`, :func:`load_signing_state`; heli-fcs keeps it next to its parameter
file, ``<params_dir>/signing_<id>.json``), written atomically after every batch of accepted
frames and before they are acted on, so a frame captured before a restart (even a ``kill -9``)
is still a replay after it. The key itself is never in that file.

The key file holds 32 bytes as 64 hexadecimal characters (a trailing newline is allowed);
``heli-fleet keygen FILE`` writes a fresh one with mode 0600. The key is read where it is used
and never appears in a parameter, a log line or an error message.
"""

from __future__ import annotations

import hashlib
import json
import os
import secrets
import time
from pathlib import Path

from heliform.mavlink import heliform_dialect as dialect

__all__ = ["KEY_BYTES", "SigningKeyError", "SigningStateError", "VerifyingParser", "load_signing_key",
           "load_signing_state", "save_signing_state", "sender_signing", "signing_timestamp", "verifier_signing",
           "write_signing_key"]

KEY_BYTES = 32
_EPOCH_2015 = 1420070400.0  # 2015-01-01T00:00:00Z, s since the Unix epoch
_NEW_STREAM_WINDOW = 6000 * 1000  # a new stream may start at most one minute (in 10 us) behind us


class SigningKeyError(ValueError):
    """A key file that cannot be used; the message names the file, never its content."""


class SigningStateError(ValueError):
    """A signing state file that cannot be read back; the message names the file and what is wrong."""


def signing_timestamp(now_s: float | None = None) -> int:
    """MAVLink signing time: 10 µs units since 2015-01-01 UTC (``now_s``: Unix time, default now)."""
    return int(((time.time() if now_s is None else now_s) - _EPOCH_2015) * 1e5)


def load_signing_key(path: str | Path) -> bytes:
    """The 32-byte key of a key file.

    Raises
    ------
    SigningKeyError
        Unreadable, or not 64 hexadecimal characters.
    """
    path = Path(path)
    try:
        text = path.read_text(encoding="ascii").strip()
    except (OSError, UnicodeDecodeError) as exc:
        raise SigningKeyError(f"{path}: cannot read the signing key: {getattr(exc, 'strerror', None) or exc}") \
            from None
    if len(text) != 2 * KEY_BYTES:
        raise SigningKeyError(f"{path}: a signing key is {2 * KEY_BYTES} hexadecimal characters, "
                              f"this file has {len(text)}")
    try:
        return bytes.fromhex(text)
    except ValueError:
        raise SigningKeyError(f"{path}: a signing key is hexadecimal (0-9, a-f)") from None


def write_signing_key(path: str | Path) -> Path:
    """Write a fresh random key to ``path`` (mode 0600; an existing file is not overwritten)."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fd = os.open(path, os.O_WRONLY | os.O_CREAT | os.O_EXCL, 0o600)
    with os.fdopen(fd, "w", encoding="ascii") as handle:
        handle.write(secrets.token_bytes(KEY_BYTES).hex() + "\n")
    return path


def verifier_signing(key: bytes) -> dialect.MAVLinkSigning:
    """The signing state a vehicle verifies with: this key, no unsigned message allowed, its clock now.

    Share one instance between the parsers of every sender address, so a replay from a new
    address meets the same stream timestamps.
    """
    state = dialect.MAVLinkSigning()
    state.secret_key = key
    state.timestamp = signing_timestamp()
    state.allow_unsigned_callback = lambda _mav, _msg_id: False
    return state


def save_signing_state(path: str | Path, signing: dialect.MAVLinkSigning, durable: bool = False) -> None:
    """Write the verifier's clock and stream timestamps to ``path`` atomically (a temporary file renamed over it).

    A process killed at any moment leaves the old file or the new one. ``durable`` also syncs it
    to the disk (survives a power cut; slower, so for periodic and shutdown saves, not per frame).
    """
    path = Path(path)
    streams = [[*key, int(ts)] for key, ts in sorted(signing.stream_timestamps.items())]
    data = json.dumps({"timestamp": int(signing.timestamp), "streams": streams}).encode()
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_name(f".{path.name}.{os.getpid()}.tmp")
    fd = os.open(tmp, os.O_WRONLY | os.O_CREAT | os.O_TRUNC, 0o600)
    try:
        with os.fdopen(fd, "wb") as handle:
            handle.write(data)
            if durable:
                handle.flush()
                os.fsync(handle.fileno())
        os.replace(tmp, path)
    except BaseException:
        tmp.unlink(missing_ok=True)
        raise


def load_signing_state(path: str | Path, signing: dialect.MAVLinkSigning) -> bool:
    """Restore what :func:`save_signing_state` wrote into ``signing`` (its clock never goes back).

    Returns False when there is no file yet (a first start).

    Raises
    ------
    SigningStateError
        The file exists but is not a signing state (its streams are not restored: no frame is
        trusted on a guess).
    """
    path = Path(path)
    try:
        data = json.loads(path.read_text(encoding="utf-8"))
    except FileNotFoundError:
        return False
    except (OSError, UnicodeDecodeError, json.JSONDecodeError) as exc:
        raise SigningStateError(f"{path}: not a signing state file ({exc}); remove it to start afresh") from None
    try:
        timestamp = int(data["timestamp"])
        streams = {(int(a), int(b), int(c)): int(ts) for a, b, c, ts in data["streams"]}
    except (KeyError, TypeError, ValueError) as exc:
        raise SigningStateError(f"{path}: not a signing state file (bad field {exc}); remove it to start afresh") \
            from None
    signing.timestamp = max(signing.timestamp, timestamp)
    for key, ts in streams.items():
        signing.stream_timestamps[key] = max(ts, signing.stream_timestamps.get(key, ts))
    return True


def sender_signing(mav: dialect.MAVLink, key: bytes, link_id: int = 0) -> None:
    """Make ``mav`` sign what it packs with ``key``, its timestamps starting from now."""
    mav.signing.secret_key = key
    mav.signing.sign_outgoing = True
    mav.signing.link_id = link_id
    mav.signing.timestamp = signing_timestamp()


class VerifyingParser(dialect.MAVLink):
    """The heliform dialect's parser, checking a signature before it trusts the frame's timestamp.

    pymavlink records a stream's timestamp before it compares the signature, so one forged frame
    with a timestamp far ahead would make every genuine frame of that stream look like a replay.
    Here the signature is checked first, then the timestamp rules (as ArduPilot does).
    """

    def check_signature(self, msgbuf: bytearray, srcSystem: int, srcComponent: int) -> bool:
        signing = self.signing
        assert signing.secret_key is not None
        digest = hashlib.sha256(signing.secret_key + bytes(msgbuf[:-6])).digest()[:6]
        if digest != bytes(msgbuf[-6:]):
            return False
        tlow, thigh = self.mav_sign_unpacker.unpack(msgbuf[-12:-6])
        timestamp = tlow + (thigh << 32)
        stream = (msgbuf[-13], srcSystem, srcComponent)
        last = signing.stream_timestamps.get(stream)
        if last is not None and timestamp <= last:
            return False  # a replay, or a frame that came too late
        if last is None and timestamp + _NEW_STREAM_WINDOW < signing.timestamp:
            return False  # a new stream more than a minute old: a replay of a recording
        signing.stream_timestamps[stream] = timestamp
        signing.timestamp = max(signing.timestamp, timestamp)
        return True
