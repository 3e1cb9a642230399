"""grainpolar.forked: one function in a forked process beside the caller's work."""

import os
import signal
import time

import numpy as np
import pytest

from grainpolar import forked


def _pid_and_sum(a):
    return os.getpid(), float(a.sum())


def _fails():
    raise ValueError("bad value from the child")


def _sleeps():
    time.sleep(30)
    return 1


def test_the_function_runs_in_another_process_and_returns_its_value():
    a = np.arange(1e6)  # inherited by fork, not pickled
    job = forked.start(_pid_and_sum, a)
    pid, total = job.result()
    assert pid != os.getpid() and total == a.sum()


def test_the_childs_exception_is_raised_in_the_caller():
    job = forked.start(_fails)
    with pytest.raises(ValueError, match="bad value from the child"):
        job.result()


def test_cancel_kills_a_child_that_inherited_a_raising_sigterm_handler():
    """The CLI turns SIGTERM into an exception; a child that inherits that handler must still stop at once
    (SIGKILL), not catch the signal and carry on (with SIGTERM it sent its result and exited 0, or, hit
    inside multiprocessing's start-up, ran on in the caller's code)."""

    def raising(signum, frame):
        raise KeyboardInterrupt("interrupted by SIGTERM")

    previous = signal.signal(signal.SIGTERM, raising)
    try:
        job = forked.start(_sleeps)
        process = job._process
        t0 = time.perf_counter()
        job.cancel()
        assert time.perf_counter() - t0 < 5.0
        assert process.exitcode == -signal.SIGKILL
    finally:
        signal.signal(signal.SIGTERM, previous)
