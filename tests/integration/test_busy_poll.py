"""Waiting for sockets with a busy-poll phase first (heliform.busy_poll)."""

from __future__ import annotations

import socket

import pytest

from heliform.busy_poll import wait_readable


@pytest.fixture
def pair():
    a, b = socket.socketpair()
    yield a, b
    a.close()
    b.close()


@pytest.mark.parametrize("spin_s", [0.0, 0.005, 1.0])
def test_a_socket_with_bytes_waiting_is_returned_whatever_the_spin(pair, spin_s: float) -> None:
    a, b = pair
    b.send(b"x")
    assert wait_readable([a], 1.0, spin_s) == [a]


@pytest.mark.parametrize("spin_s", [0.0, 0.002, 0.05])
def test_nothing_to_read_gives_an_empty_list_once_the_timeout_has_passed(pair, spin_s: float) -> None:
    a, _ = pair
    assert wait_readable([a], 0.01, spin_s) == []


def test_bytes_that_arrive_after_the_spin_are_still_seen_in_the_sleeping_wait(pair) -> None:
    import threading

    a, b = pair
    timer = threading.Timer(0.05, lambda: b.send(b"late"))
    timer.start()
    try:
        assert wait_readable([a], 2.0, spin_s=0.001) == [a]
    finally:
        timer.join()
    assert a.recv(16) == b"late"
