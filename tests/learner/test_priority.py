"""run.learner_nice: the learner's training threads yield the cores to actors; threads
started before (Zenoh's) and the rest of the process keep their priority."""

from __future__ import annotations

import os
import threading

import pytest

from ddfg import config as C
from learner.service import lower_priority

pytestmark = pytest.mark.skipif(not hasattr(os, "setpriority"), reason="no thread priorities")


def _nice() -> int:
    return os.getpriority(os.PRIO_PROCESS, threading.get_native_id())


def test_lower_priority_is_per_thread_and_inherited():
    before = _nice()
    seen = {}

    def training_thread():
        lower_priority(before + 5)
        seen["self"] = _nice()
        child = threading.Thread(target=lambda: seen.setdefault("child", _nice()))
        child.start()
        child.join()

    t = threading.Thread(target=training_thread)
    t.start()
    t.join()
    assert seen == {"self": before + 5, "child": before + 5}
    assert _nice() == before  # the calling process's other threads are untouched


def test_zero_leaves_the_priority_alone():
    seen = {}

    def thread():
        lower_priority(0)
        seen["nice"] = _nice()

    before = _nice()
    t = threading.Thread(target=thread)
    t.start()
    t.join()
    assert seen["nice"] == before


def test_config_range_is_checked():
    assert C.load_config(None, ["run.learner_nice=10"]).run.learner_nice == 10
    with pytest.raises(C.ConfigError, match="run.learner_nice"):
        C.load_config(None, ["run.learner_nice=25"])
