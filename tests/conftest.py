"""Suite-wide collection rules: a test's kind is its folder.

- ``unit/``: in-process tests and short command-line runs, no network;
- ``loopback/``: processes talking MAVLink or Zenoh on 127.0.0.1;
- ``flights/``: real-time flights of the daemon against the simulator.

Each test is marked with its kind (``-m unit``, ``-m "not flights"``). The default suite
runs on two pytest-xdist workers (``-n 2 --dist loadgroup``, pyproject.toml); loopback
and flight tests are one xdist group, so they run one at a time beside the unit tests.
"""

from __future__ import annotations

from pathlib import Path

import pytest

KINDS = ("unit", "loopback", "flights")
REAL_TIME_KINDS = ("loopback", "flights")


def pytest_collection_modifyitems(config, items):
    for item in items:
        kind = Path(str(item.fspath)).parent.name
        if kind not in KINDS:
            raise pytest.UsageError(f"{item.nodeid}: tests live in tests/{{{','.join(KINDS)}}}/")
        item.add_marker(getattr(pytest.mark, kind))
        if kind in REAL_TIME_KINDS:
            item.add_marker(pytest.mark.xdist_group("real-time"))
