"""Survey planners: the receding-horizon active planner and the coverage baseline."""

from .active import ActivePlanner, ActivePlannerConfig
from .coverage import CoveragePlan, CoverageConfig, plan_coverage

__all__ = ["ActivePlanner", "ActivePlannerConfig", "CoveragePlan", "CoverageConfig", "plan_coverage"]
