"""The flight daemon (``shadowwing run``), one responsibility per file, in data-flow
order (docs/daemon.md, *One track sample, file by file*)."""
