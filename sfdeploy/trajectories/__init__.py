"""Reference trajectories (batched) and the flight plans built from them."""

from .base import Stacked, Trajectory
from .library import FIGURE8_PERIODS, PENTAGRAM_SPEEDS, TRAJECTORIES, FigureEight, make_trajectory

__all__ = ["FIGURE8_PERIODS", "PENTAGRAM_SPEEDS", "TRAJECTORIES", "FigureEight", "Stacked", "Trajectory",
           "make_trajectory"]
from .plan import FlightPlan, Phase  # noqa: E402

__all__ += ["FlightPlan", "Phase"]
