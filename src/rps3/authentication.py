"""Authenticated valve commands: a per-run key only the graph's user can read, and a seal on every
command that proves it came from a holder of the key.

Any process on the host can publish well-formed ROS 2 messages, and the Fast DDS of the registry
wheels has no security plugins, so the proof lives in the application. The seal is HMAC-SHA256
(RFC 2104, FIPS 198-1) over the command's sample stamp, the controller's epoch and its three
voltages, truncated to 128 bits (NIST SP 800-107 allows truncation to 64 bits and more). The key
is 32 random bytes, hex in a file of mode 0600; a file other users can read is refused. A replay
of a sealed command is refused by the plant's stamp checks (a command older than the newest one
taken, or older than the watchdog), not by the seal.

No ROS here: the controller and the plant node call :func:`seal_command` and
:meth:`CommandKey.verify_command`.
"""
from __future__ import annotations

import hashlib
import hmac
import os
import secrets
import stat
import struct
from pathlib import Path

KEY_BYTES = 32
SEAL_BYTES = 16
_COMMAND = struct.Struct("<qq3d")


class CommandKeyError(ValueError):
    """The key file is missing, malformed or readable by others; the message names the path."""


class CommandKey:
    """The run's key, read from ``path`` (:meth:`load`) or made there (:meth:`create`)."""

    def __init__(self, secret: bytes, path: Path | None = None):
        if len(secret) != KEY_BYTES:
            raise CommandKeyError(f"command key{'' if path is None else ' ' + str(path)}: {len(secret)} bytes, "
                                  f"expected {KEY_BYTES}")
        self._secret = bytes(secret)
        self.path = path

    @classmethod
    def create(cls, path: Path) -> "CommandKey":
        """A fresh random key written to ``path`` (mode 0600, created: an existing file is an error)."""
        path = Path(path)
        path.parent.mkdir(parents=True, exist_ok=True)
        secret = secrets.token_bytes(KEY_BYTES)
        try:
            fd = os.open(path, os.O_WRONLY | os.O_CREAT | os.O_EXCL, 0o600)
        except FileExistsError:
            raise CommandKeyError(f"command key {path}: exists already (one key per run)") from None
        with os.fdopen(fd, "w") as out:
            out.write(secret.hex() + "\n")
        return cls(secret, path)

    @classmethod
    def load(cls, path: Path) -> "CommandKey":
        """The key in ``path``; CommandKeyError when it is missing, malformed or readable by others."""
        path = Path(path)
        try:
            mode = path.stat().st_mode
            text = path.read_text().strip()
        except OSError as exc:
            raise CommandKeyError(f"command key {path}: {exc.strerror}") from None
        if mode & (stat.S_IRWXG | stat.S_IRWXO):
            raise CommandKeyError(f"command key {path}: mode {stat.S_IMODE(mode):04o} lets other users read "
                            f"it (chmod 600 {path})")
        try:
            secret = bytes.fromhex(text)
        except ValueError:
            raise CommandKeyError(f"command key {path}: not hex") from None
        return cls(secret, path)

    def seal_command(self, stamp_ns: int, epoch: int, voltages) -> str:
        """The command's seal, hex (2 x SEAL_BYTES characters)."""
        message = _COMMAND.pack(int(stamp_ns), int(epoch), *(float(v) for v in voltages))
        return hmac.new(self._secret, message, hashlib.sha256).digest()[:SEAL_BYTES].hex()

    def verify_command(self, seal: str, stamp_ns: int, epoch: int, voltages) -> bool:
        """True when ``seal`` is this key's for the command (constant-time comparison)."""
        return hmac.compare_digest(str(seal), self.seal_command(stamp_ns, epoch, voltages))

    def seal_text(self, text: str) -> str:
        """The seal of a text document (a gate report, an e-stop reset)."""
        return hmac.new(self._secret, text.encode(), hashlib.sha256).digest()[:SEAL_BYTES].hex()

    def verify_text(self, seal: str, text: str) -> bool:
        return hmac.compare_digest(str(seal), self.seal_text(text))


def default_key_path() -> Path:
    """Where a node started by hand finds the key (and the first one to start makes it):
    ``$ROS_HOME/rps3/command.key``, ROS_HOME defaulting to ``~/.ros`` as in ROS 2."""
    home = os.environ.get("ROS_HOME") or os.path.join(os.path.expanduser("~"), ".ros")
    return Path(home) / "rps3" / "command.key"


def load_or_create(path: Path) -> CommandKey:
    """The key in ``path``, made there first if there is none (of two nodes that start together,
    one makes it and the other reads it)."""
    path = Path(path)
    try:
        return CommandKey.create(path)
    except CommandKeyError:
        if not path.exists():
            raise
    for _ in range(50):                          # the maker may not have written it yet
        try:
            return CommandKey.load(path)
        except CommandKeyError as exc:
            if "not hex" not in str(exc) and "bytes, expected" not in str(exc):
                raise
        import time
        time.sleep(0.01)
    return CommandKey.load(path)
