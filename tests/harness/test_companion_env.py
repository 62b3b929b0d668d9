"""The companions' thread pools: a fair share of the cores each, unless the environment says otherwise."""

from __future__ import annotations

import pytest

from sitl_harness.companions import THREAD_ENV, companion_env


def test_three_companions_on_two_cores_get_one_thread_each(monkeypatch: pytest.MonkeyPatch) -> None:
    for name in THREAD_ENV:
        monkeypatch.delenv(name, raising=False)
    env = companion_env(3, cores=2)
    assert all(env[name] == "1" for name in THREAD_ENV)
    assert all(companion_env(2, cores=8)[name] == "4" for name in THREAD_ENV)


def test_a_setting_in_the_environment_is_kept(monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.setenv("NUMBA_NUM_THREADS", "2")
    monkeypatch.delenv("OPENCV_FOR_THREADS_NUM", raising=False)
    env = companion_env(3, cores=2)
    assert env["NUMBA_NUM_THREADS"] == "2" and env["OPENCV_FOR_THREADS_NUM"] == "1"
