"""Throttled key attempts (issue 19, D11): the viser unlock allows a few wrong keys per client and in total per
window; beyond, attempts are refused without being checked, and the window passing allows them again."""

from __future__ import annotations

from lanechange.server.security import AttemptThrottle


class Clock:
    def __init__(self) -> None:
        self.now = 100.0

    def __call__(self) -> float:
        return self.now


def test_wrong_keys_are_throttled_per_client_and_in_total():
    clock = Clock()
    throttle = AttemptThrottle(per_client=3, total=5, window_s=60.0, clock=clock)
    for _ in range(3):
        assert throttle.allowed("a")
        throttle.failed("a")
    assert not throttle.allowed("a") and throttle.allowed("b")  # one client's guesses do not lock out another
    throttle.failed("b")
    throttle.failed("c")
    assert not throttle.allowed("d")  # five failures in the window, from anyone: nobody may guess now
    clock.now += 59.9
    assert not throttle.allowed("a")
    clock.now += 0.2
    assert throttle.allowed("a") and throttle.allowed("d")
