"""``shadowwing demo``: the built-in simulator flown end to end through the daemon. In flow
order: command (the entry, exit status) -> config (files and arguments), sched (the unit's
CPU scheduling), hub (the Zenoh router) -> flight (the processes, on processes' children and
signals) -> summary (the flown trajectory against the true target) -> display."""
