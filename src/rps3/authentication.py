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


# ---- signed e-stop resets ------------------------------------------------------------------------
# Anyone may latch the e-stop; only a holder of the run's key may clear it. A reset is a short JSON
# document, sealed: the platform it is for and when it was issued (the host's wall clock: the
# issuer and the plant share the host). The plant takes one only if it is fresh and newer than the
# last it took, so a recorded reset cannot be replayed.
RESET_MAX_AGE_NS = 5_000_000_000      # a reset older than this (or from further ahead) is stale


def seal_reset(key: CommandKey, platform: str, issued_ns: int) -> str:
    """The sealed reset of ``platform``'s e-stop (the namespace, '' for none), issued at ``issued_ns``
    (wall clock, ns): the text to publish on the plant's ``estop_reset`` topic."""
    import json
    doc = {"platform": str(platform), "issued_ns": int(issued_ns)}
    doc["seal"] = key.seal_text(json.dumps(doc, sort_keys=True))
    return json.dumps(doc, sort_keys=True)


class ResetVerifier:
    """The plant's check of a reset (:func:`seal_reset`): sealed with its key, for its platform,
    issued within RESET_MAX_AGE_NS of ``now_ns`` and after the last reset it took.
    :meth:`accept` raises rps3.safety.InputRejected naming the field otherwise."""

    def __init__(self, key: CommandKey, platform: str, max_age_ns: int = RESET_MAX_AGE_NS):
        self.key, self.platform, self.max_age_ns = key, str(platform), int(max_age_ns)
        self.last_issued_ns = -1

    def accept(self, text: str, now_ns: int) -> int:
        """The reset's issue time when it is taken."""
        import json
        from .safety import InputRejected
        try:
            doc = json.loads(text)
        except (TypeError, ValueError) as error:
            raise InputRejected("estop_reset", f"not JSON: {error}") from None
        if not isinstance(doc, dict) or set(doc) != {"platform", "issued_ns", "seal"}:
            raise InputRejected("estop_reset", "expected a JSON object with exactly platform, issued_ns and "
                                               "seal (made by ./rps3 estop reset)")
        seal = doc.pop("seal")
        if not isinstance(doc["issued_ns"], int) or not isinstance(doc["platform"], str):
            raise InputRejected("estop_reset.issued_ns", "issued_ns must be an integer (ns), platform a string")
        if not self.key.verify_text(seal, json.dumps(doc, sort_keys=True)):
            raise InputRejected("estop_reset.seal", "does not match: not from a holder of the run's key")
        if doc["platform"] != self.platform:
            raise InputRejected("estop_reset.platform", f"{doc['platform']!r} is not this platform "
                                                        f"({self.platform!r})")
        age = int(now_ns) - doc["issued_ns"]
        if abs(age) > self.max_age_ns:
            raise InputRejected("estop_reset.issued_ns", f"{age / 1e9:+.3f} s old: a reset is taken only within "
                                                         f"{self.max_age_ns / 1e9:g} s of its issue")
        if doc["issued_ns"] <= self.last_issued_ns:
            raise InputRejected("estop_reset.issued_ns", "not newer than the last reset taken (a replay)")
        self.last_issued_ns = doc["issued_ns"]
        return doc["issued_ns"]
