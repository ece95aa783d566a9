"""Suite-wide collection rules: a test's kind is its folder.

- ``unit/``: in-process tests and short command-line runs, no network;
- ``loopback/``: processes talking MAVLink or Zenoh on 127.0.0.1;
- ``flights/``: real-time flights of the daemon against the simulator.

Each test is marked with its kind (``-m unit``, ``-m "not flights"``). The default suite
runs on two pytest-xdist workers (``-n 2 --dist loadgroup``, pyproject.toml); loopback
and flight tests are one xdist group, so they run one at a time beside the unit tests,
which run at nice 19 so that the real-time flights beside them get the CPU first, as the
daemon's unit gives it the CPU before a companion computer's other work.
"""

from __future__ import annotations

import os
from pathlib import Path

import pytest

KINDS = ("unit", "loopback", "flights")
REAL_TIME_KINDS = ("loopback", "flights")
UNIT_NICE = 19  # the weakest share: the real-time flights beside them miss fewer slots


def pytest_collection_modifyitems(config, items):
    for item in items:
        kind = Path(str(item.fspath)).parent.name
        if kind not in KINDS:
            raise pytest.UsageError(f"{item.nodeid}: tests live in tests/{{{','.join(KINDS)}}}/")
        item.add_marker(getattr(pytest.mark, kind))
        if kind in REAL_TIME_KINDS:
            item.add_marker(pytest.mark.xdist_group("real-time"))


@pytest.fixture(autouse=True)
def _unit_tests_yield_the_cpu(request):
    if Path(str(request.node.fspath)).parent.name != "unit":
        yield
        return
    before = os.getpriority(os.PRIO_PROCESS, 0)
    os.setpriority(os.PRIO_PROCESS, 0, max(before, UNIT_NICE))  # raising niceness is always allowed
    yield
    try:  # back for a flight this worker may run next; a non-root worker stays at 19
        os.setpriority(os.PRIO_PROCESS, 0, before)
    except PermissionError:
        pass
