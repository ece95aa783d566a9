"""Suite-wide collection rules.

The default suite runs on two pytest-xdist workers (``-n 2 --dist loadgroup`` in
pyproject.toml). Every module that flies processes on loopback in real time (daemon,
simulator, Zenoh router, MAVLink peers) is one xdist group, so those flights run one at
a time on one worker, as they did before; the planner's computations run beside them on
the other worker.
"""

from __future__ import annotations

import pytest

# processes on loopback with timing that matters (flights, MAVLink and Zenoh peers), and
# test_console's experiments, whose pool takes both cores
REAL_TIME_MODULES = frozenset({
    "test_console", "test_daemon_e2e", "test_daemon_mavlink", "test_daemon_zenoh",
    "test_dashboard", "test_demo", "test_demo_signals", "test_mavlink2", "test_reliability",
    "test_security",
    "test_sim_fidelity_wire", "test_sim_mavlink", "test_systemd", "test_target_zenoh",
})


def pytest_collection_modifyitems(config, items):
    for item in items:
        if item.module.__name__ in REAL_TIME_MODULES:
            item.add_marker(pytest.mark.xdist_group("real-time"))
