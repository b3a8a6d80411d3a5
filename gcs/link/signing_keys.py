"""Per-vehicle MAVLink 2 signing keys: files of 64 hex digits (32 secret bytes) that only their
owner may read (mode 0600).  A key is never logged, printed or put in a summary: only its path
and an 8-hex-digit fingerprint (SHA-256 of the key) that tells two keys apart.

``formation-gcs keys new --fleet F`` writes one per vehicle (:func:`new_key_file`); the fleet
file names it per vehicle (``key: keys/solo-1.key``, relative to the fleet file); preflight
installs it with SETUP_SIGNING and the link adapter signs with it (:mod:`gcs.link.link_adapter`).
"""

from __future__ import annotations

import hashlib
import os
import secrets
import stat
from pathlib import Path

KEY_BYTES = 32


class KeyFileError(ValueError):
    """A key file that is missing, readable by others, or not a key: the message names the file."""


def fingerprint(key: bytes) -> str:
    return hashlib.sha256(key).hexdigest()[:8]


def default_key_path(fleet_path: Path, name: str) -> Path:
    """Where ``keys new`` puts a vehicle's key when the fleet file names none: ``keys/<name>.key``
    beside the fleet file."""
    return Path(fleet_path).resolve().parent / "keys" / f"{name}.key"


def new_key_file(path: Path, *, replace: bool = False) -> bytes:
    """Write a fresh random key to ``path`` (mode 0600, its folder 0700 when made here); the key.
    KeyFileError if the file exists and ``replace`` is not set."""
    path = Path(path)
    if path.exists() and not replace:
        raise KeyFileError(f"{path}: a key is already there (--replace to make a new one; the vehicle then needs "
                           "it installed by the next preflight)")
    if not path.parent.exists():
        path.parent.mkdir(parents=True, mode=0o700)
    key = secrets.token_bytes(KEY_BYTES)
    tmp = path.with_name(path.name + ".new")
    fd = os.open(tmp, os.O_WRONLY | os.O_CREAT | os.O_TRUNC, 0o600)
    try:
        os.fchmod(fd, 0o600)  # whatever the umask
        os.write(fd, (key.hex() + "\n").encode())
    finally:
        os.close(fd)
    os.replace(tmp, path)
    return key


def read_key(path: Path) -> bytes:
    """The key in ``path``; KeyFileError naming the file and what is wrong with it."""
    path = Path(path)
    try:
        st = path.stat()
    except FileNotFoundError:
        raise KeyFileError(f"{path}: no such key file (formation-gcs keys new --fleet FLEET makes one)") from None
    except OSError as exc:
        raise KeyFileError(f"{path}: cannot be read ({exc.strerror})") from None
    if not stat.S_ISREG(st.st_mode):
        raise KeyFileError(f"{path}: not a file")
    if st.st_mode & 0o077:
        raise KeyFileError(f"{path}: readable by others (mode {stat.S_IMODE(st.st_mode):03o}); a signing key must be "
                           f"its owner's only: chmod 600 {path}")
    try:
        text = path.read_text().strip()
    except (OSError, UnicodeDecodeError):
        raise KeyFileError(f"{path}: not a key file (64 hex digits)") from None
    try:
        key = bytes.fromhex(text)
    except ValueError:
        key = b""
    if len(key) != KEY_BYTES:
        raise KeyFileError(f"{path}: not a key file (64 hex digits)")
    if not any(key):
        raise KeyFileError(f"{path}: an all-zero key turns signing off on ArduPilot; make a new one")
    return key
