"""Supervised child processes, for real: messages, a crash, a hang, an orphan, a polite stop."""

from __future__ import annotations

import os
import signal
import time

import pytest

from fmu_falsifier.supervisor import ExitStatus, ProcessLost, Supervised, prepare_child, wait_any


def echo(conn) -> None:
    """Answer every message with itself; ``"crash"`` kills the process with SIGSEGV, ``"hang"`` hangs."""
    prepare_child()
    while True:
        msg = conn.recv()
        if msg is None:
            return
        if msg == "crash":
            os.kill(os.getpid(), signal.SIGSEGV)
        if msg == "hang":
            time.sleep(600)
        if msg == "exit":
            os._exit(7)
        conn.send(msg)


def test_messages_go_both_ways_and_stop_is_polite():
    child = Supervised(echo, name="test-echo")
    try:
        child.send({"x": [1, 2]})
        assert child.receive(timeout=60) == {"x": [1, 2]}
        wait_any([child], 0.01)
        assert not child.poll()
    finally:
        child.stop()
    assert child.exit_status().code == 0          # it ended by itself (None down the pipe)
    child.stop()                                  # idempotent


def test_a_crash_is_a_lost_process_naming_the_signal():
    child = Supervised(echo)
    try:
        child.send("crash")
        with pytest.raises(ProcessLost) as info:
            child.receive(timeout=60)
    finally:
        child.stop(graceful=False)
    assert info.value.reason == "signal" and info.value.status.signal == "SIGSEGV"
    assert info.value.status.short() == "signal SIGSEGV"
    assert info.value.status.long().startswith("signal SIGSEGV (")
    with pytest.raises(ProcessLost):
        child.send("anything")


def test_a_hang_is_a_timeout_and_the_child_can_be_killed():
    child = Supervised(echo)
    try:
        child.send("ping")
        assert child.receive(timeout=60) == "ping"
        child.send("hang")
        t0 = time.monotonic()
        with pytest.raises(ProcessLost) as info:
            child.receive(timeout=0.5)
        assert info.value.reason == "timeout" and info.value.status is None
        assert 0.4 < time.monotonic() - t0 < 10 and child.alive
    finally:
        child.stop(graceful=True, grace=0.5)      # it does not answer: killed after the grace period
    assert not child.alive and child.exit_status().reason == "signal"


def test_an_exit_status_is_reported():
    child = Supervised(echo)
    try:
        child.send("exit")
        with pytest.raises(ProcessLost) as info:
            child.receive(timeout=60)
    finally:
        child.stop(graceful=False)
    assert info.value.reason == "exit" and info.value.status.short() == "exit status 7"


@pytest.mark.parametrize("code, short", [(None, "no exit status"), (0, "exit status 0"), (-9, "signal SIGKILL"),
                                         (-99, "signal 99")])
def test_exit_status_texts(code, short):
    assert ExitStatus(code).short() == short
