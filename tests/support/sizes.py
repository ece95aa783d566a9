"""Experiment sizes small enough for the default suite."""

from __future__ import annotations

from service.research import catalogue

TINY = catalogue.Sizes(duration_s=1.0, horizons=(4, 6, 8), pareto_duration_s=1.0,
                pareto_mu1=(0.3, 0.7), battery_duration_s=1.0, convergence_slots=(0, 1),
                pareto_nonbinding_mu1=(0.3,), seeds=2, iteration_caps=(1, 3),
                offline_caps=(1, 3), manoeuvre_horizon=8)
