"""``shadowwing demo``: the built-in simulator flown end to end through the daemon. In flow
order: command (the entry, exit status) -> config, sched, hub (the files, the daemon's CPU
scheduling, the Zenoh router) -> flight (starts and stops the children of processes) ->
summary (the flown trajectory against the true target) -> display."""
