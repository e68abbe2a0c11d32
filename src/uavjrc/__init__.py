"""uavjrc: UAV swarm deployment for joint radar-communication search and rescue.

The paper's Distributed Joint Radar-Communication algorithm (DJRC), the
baselines FROC and ORFC, and a centralised optimum, behind one entry point::

    from uavjrc import Scenario, solve
    result = solve(Scenario.demo(), method="djrc")
"""

from . import formats  # noqa: F401  (its writers register the export formats and SolveResult.plot, .to_kml, ...)
from .core.channel import ChannelModel, ElevationAngleChannel, FixedProbabilityChannel
from .core.errors import InputError
from .core.evaluation import Deployment, Evaluation, Violation, evaluate
from .core.params import PARAM_NAMES, Params, make_params
from .scenario.result import History, SolveResult
from .scenario.scenario import Scenario, load_scenario
from .solvers import methods, register, solve, solve_batch

__version__ = "0.1.0"

__all__ = [
    "PARAM_NAMES",
    "ChannelModel",
    "Deployment",
    "ElevationAngleChannel",
    "Evaluation",
    "FixedProbabilityChannel",
    "History",
    "InputError",
    "Params",
    "Scenario",
    "SolveResult",
    "Violation",
    "__version__",
    "evaluate",
    "load_scenario",
    "make_params",
    "methods",
    "register",
    "solve",
    "solve_batch",
]
