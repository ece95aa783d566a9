"""The planner's benchmarks: command (``shadowwing bench``: sweep, per_slot and soak in one
JSON report) and gates (``python -m service.bench``: per_slot, missions or grid for one
planner configuration), both on common (the reference, the real-time scenario, quality)."""
