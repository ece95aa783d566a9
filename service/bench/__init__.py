"""The planner's benchmarks: ``shadowwing bench`` (command: the horizon sweep, the per-slot
gate, the soak, one JSON report) and ``python -m service.bench`` (gates: one planner
configuration through the per-slot, mission or graded-grid gate); common holds what they share."""
