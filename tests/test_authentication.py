"""The valve commands' seal (rps3.authentication): only a holder of the run's key can make one,
any change to the command breaks it, and a key file other users can read is refused."""
import os
import stat

import numpy as np
import pytest

from rps3.authentication import CommandKey, CommandKeyError, SEAL_BYTES, load_or_create


def test_a_seal_is_the_keys_and_breaks_with_any_field_of_the_command(tmp_path):
    key = CommandKey.create(tmp_path / "command.key")
    other = CommandKey.create(tmp_path / "other.key")
    command = (1_797_000_000_123_000_000, 42, np.array([5.5, 4.25, 6.0]))
    seal = key.seal_command(*command)
    assert len(seal) == 2 * SEAL_BYTES and key.verify_command(seal, *command)
    assert not other.verify_command(seal, *command)                     # another key
    stamp, epoch, u = command
    for changed in ((stamp + 1_000_000, epoch, u), (stamp, epoch + 1, u), (stamp, epoch, u + [0, 0, 1e-9])):
        assert not key.verify_command(seal, *changed)
    assert not key.verify_command("0" * 2 * SEAL_BYTES, *command)
    assert not key.verify_command("", *command)


def test_the_key_file_is_private_and_made_once(tmp_path):
    path = tmp_path / "keys" / "command.key"
    key = CommandKey.create(path)
    assert stat.S_IMODE(path.stat().st_mode) == 0o600
    assert CommandKey.load(path).seal_text("reset") == key.seal_text("reset")
    with pytest.raises(CommandKeyError, match="exists already"):
        CommandKey.create(path)
    assert load_or_create(path).seal_text("x") == key.seal_text("x")      # made once, then read
    os.chmod(path, 0o644)
    with pytest.raises(CommandKeyError, match=r"mode 0644 lets other users read it \(chmod 600"):
        CommandKey.load(path)


def test_a_missing_or_malformed_key_file_is_refused_naming_it(tmp_path):
    with pytest.raises(CommandKeyError, match="missing.key"):
        CommandKey.load(tmp_path / "missing.key")
    bad = tmp_path / "bad.key"
    bad.write_text("not a key")
    os.chmod(bad, 0o600)
    with pytest.raises(CommandKeyError, match="bad.key: not hex"):
        CommandKey.load(bad)
    short = tmp_path / "short.key"
    short.write_text("abcd")
    os.chmod(short, 0o600)
    with pytest.raises(CommandKeyError, match="short.key: 2 bytes, expected 32"):
        CommandKey.load(short)


def test_a_gate_report_is_sealed_and_a_forged_or_unsealed_one_refused(tmp_path):
    """The controller acts on valve_gate (it holds or re-initialises): with the key, only the
    plant's sealed report passes; readers without the key (the recorder, the analysis) read it."""
    import json
    from rps3.safety import InputRejected
    from rps3.supervisor import GateStatus
    key = CommandKey.create(tmp_path / "command.key")
    report = GateStatus("holding", "estop", 17, 1_000_000_000, "e-stop: button")
    sealed = report.to_json(key)
    assert GateStatus.from_json(sealed, key) == report and GateStatus.from_json(sealed) == report
    tampered = json.loads(sealed)
    tampered["reason"] = "watchdog"
    with pytest.raises(InputRejected, match="valve_gate.seal.*does not match"):
        GateStatus.from_json(json.dumps(tampered), key)
    with pytest.raises(InputRejected, match="valve_gate.seal.*missing"):
        GateStatus.from_json(report.to_json(), key)
    other = CommandKey.create(tmp_path / "other.key")
    with pytest.raises(InputRejected, match="does not match"):
        GateStatus.from_json(report.to_json(other), key)


def test_an_estop_reset_is_taken_only_sealed_fresh_for_this_platform_and_once(tmp_path):
    import json
    from rps3.authentication import RESET_MAX_AGE_NS, ResetVerifier, seal_reset
    from rps3.safety import InputRejected
    key = CommandKey.create(tmp_path / "command.key")
    other = CommandKey.create(tmp_path / "other.key")
    now = 1_797_000_000_000_000_000
    verifier = ResetVerifier(key, "seat1")
    refused = {
        "estop_reset.seal": [seal_reset(other, "seat1", now),
                             json.dumps({**json.loads(seal_reset(key, "seat1", now)), "issued_ns": now + 1})],
        "estop_reset.platform": [seal_reset(key, "seat2", now)],
        "estop_reset.issued_ns": [seal_reset(key, "seat1", now - RESET_MAX_AGE_NS - 1),
                                  seal_reset(key, "seat1", now + RESET_MAX_AGE_NS + 1)],
        "estop_reset": ["", "[]", '{"platform": "seat1", "issued_ns": 1}'],
    }
    for field, texts in refused.items():
        for text in texts:
            with pytest.raises(InputRejected) as error:
                verifier.accept(text, now)
            assert error.value.field == field, (text, error.value)
    first = seal_reset(key, "seat1", now - 1_000_000)
    assert verifier.accept(first, now) == now - 1_000_000
    with pytest.raises(InputRejected, match="replay"):
        verifier.accept(first, now + 1_000_000)             # the same reset, sent again
    with pytest.raises(InputRejected, match="replay"):
        verifier.accept(seal_reset(key, "seat1", now - 2_000_000), now)   # an older one
    assert verifier.accept(seal_reset(key, "seat1", now), now) == now
