"""The planner as a library: plan one slot of tailing a target that flies east."""
import numpy as np

from planner import MonitorState, MpcPlanner, PlannerSettings, TargetForecast, VehicleModel

settings = PlannerSettings(horizon=30)  # L = 30 slots of 0.2 s
planner = MpcPlanner(settings, VehicleModel())  # Table I fixed wing, solar, 4000 J battery
state = MonitorState(t_s=0.0, position_m=np.array([-10.0, 0.0, 110.0]),
                     velocity_m_s=np.array([10.0, 0.0, 0.0]), battery_j=4000.0)
t_s = settings.slot_s * np.arange(1, settings.horizon + 1)  # the ends of the next L slots
east_m = np.column_stack([10.0 * t_s, np.zeros_like(t_s), np.full_like(t_s, 100.0)])
forecast = TargetForecast(t_s=t_s, position_m=east_m, sigma_m=np.zeros_like(t_s))
result = planner.step(state, forecast)
print(result.status.value, result.plan.position_m[1].round(2))
