"""Waiting on a running graph from a test: poll a condition, fail naming what did not happen."""
import time


def wait_until(condition, timeout: float, what: str, poll: float = 0.05) -> None:
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        if condition():
            return
        time.sleep(poll)
    raise AssertionError(f"{what}: not within {timeout} s")
