"""Evaluate a deployment: every figure of merit and every constraint of problem P.

This is the single audit used by every solver, the command line and the
tests: a result's ``feasible`` flag is whatever this function says about its
positions, power splits and FBS. The audit is :meth:`System.evaluate
<uavjrc.core.system.System.evaluate>`; the data types are in :mod:`uavjrc.core.deployment`.
"""

from __future__ import annotations

from . import model
from .channel import ChannelModel
from .deployment import Deployment, Evaluation, Violation
from .params import Params
from .system import FEASIBILITY_RTOL, MAX_LISTED_PAIRS, System, close_pairs, evaluate_system, separation_violations
from .validation import as_number_array, normalise_weights


def evaluate(deployment: Deployment, params: Params, channel: ChannelModel = model.PAPER_CHANNEL) -> Evaluation:
    """Compute radar SNR, range, SINR, rate, totals and constraint violations.

    Parameters
    ----------
    deployment : Deployment
        Targets, UAV positions, power splits and FBS position.
    params : Params
        System parameters.
    channel : ChannelModel, optional
        UAV-FBS channel model; the paper's fixed-probability model by default.

    Returns
    -------
    Evaluation
        Every figure and the list of violated constraints (C1-C8 and the FBS
        height margin), each with its value and limit. Figures are computed
        with ``gamma`` clipped to [0, 1]; a ``gamma`` outside is reported as C8.
    """
    if not isinstance(deployment, Deployment):
        raise TypeError(f"deployment must be a Deployment (see Deployment.build), got {type(deployment).__name__}")
    if not isinstance(params, Params):
        raise TypeError(f"params must be a Params object, got {type(params).__name__}")
    if not callable(getattr(channel, "gain", None)):
        raise TypeError(f"channel must be a ChannelModel, got {type(channel).__name__}")
    return evaluate_system(deployment, System(params, channel))


__all__ = [
    "FEASIBILITY_RTOL",
    "MAX_LISTED_PAIRS",
    "Deployment",
    "Evaluation",
    "Violation",
    "as_number_array",
    "close_pairs",
    "evaluate",
    "evaluate_system",
    "normalise_weights",
    "separation_violations",
]
