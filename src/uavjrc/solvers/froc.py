"""FROC, Fixed Radar Optimised Communications: the comms-first baseline (docs/reference.md §4).

Every UAV keeps the fixed power split ``gamma_fixed`` and sits on its path
towards the FBS (see :mod:`uavjrc.solvers.path`) as far along as its radar
still reaches its target, i.e. at d_mn = R_m: the best comms position whose
radar just holds. The FBS is placed by P2; placement and FBS update alternate
until the FBS moves less than ``fbs_move_tol_m``.

A UAV whose radar range is longer than its whole path (its target lies
within R_m of the point below the FBS) sits at the path end instead, below
the FBS; such UAVs are listed in ``result.info["capped_uavs"]``. Capped UAVs
would all meet at that one point, so with ``separate=True`` (the default) a
UAV ending closer than d_g to one of lower index backs off along its own
path until it is d_g away (``info["yielded_uavs"]``): its radar keeps
holding, only its comms suffers. With ``separate=False`` they stay put and
the audit reports C3.
"""

from __future__ import annotations

import numpy as np

from ..core import model
from ..core.channel import make_channel
from ..core.resources import BYTES_PER_PAIR, count_close_pairs, memory_limit
from ..scenario.scenario import Scenario
from . import register
from .common import Style, initial_fbs, names, start_positions
from .path import Layouts, PathBaseline, PathOptions, Placement
from .path_geometry import FbsPath, separate


class FrocOptions(PathOptions):
    """FROC options: those of :class:`~uavjrc.solvers.path.PathOptions`."""


@register
class FROC(PathBaseline):
    """Fixed Radar Optimised Communications; built like every solver, with :class:`FrocOptions`."""

    name = "froc"
    Options = FrocOptions
    label = "FROC"
    style = Style("C1", "s")
    paper, optimum_seed = True, 2  # registry facts (uavjrc.solvers)
    resource_advice = (
        "UAVs whose radar outreaches their path all meet below the FBS and every C3 repair round lists their "
        "pairs; set separate=false (C3 is then reported, not repaired), lower gamma_fixed, spread the targets "
        "or use djrc"
    )

    @classmethod
    def estimate_bytes(cls, scenario: Scenario, options: FrocOptions) -> int:
        """Peak memory [bytes]: O(M) state, the history, and the UAV pairs of the first C3 repair round.

        The pairs are counted (not listed) on the first placement, before
        any repair: where many UAVs meet below the FBS they number O(M^2).
        Where even all M (M - 1) / 2 pairs would fit in the memory limit (up
        to about 3,000 UAVs) that bound is the estimate, without placing the
        swarm: the run is then never refused, counted or not.
        """
        need = super().estimate_bytes(scenario, options)
        if options.separate:
            m = scenario.n_targets
            bound = need + BYTES_PER_PAIR * (m * (m - 1) // 2)
            if bound <= memory_limit():
                return bound
            solver = cls(scenario, options, make_channel(None))
            start, _ = start_positions(scenario.targets, scenario.params)
            path, s, _, _ = solver.unseparated(start, initial_fbs(scenario.targets, start[:, 2], scenario.params))
            need += BYTES_PER_PAIR * count_close_pairs(path.points(s), scenario.params.d_g_m)
        return need

    def unseparated(self, start: np.ndarray, fbs: np.ndarray) -> tuple[FbsPath, np.ndarray, np.ndarray, np.ndarray]:
        """The placement before the C3 repair: paths, path parameters, capped and out-of-range UAVs."""
        return self._unseparated(Layouts.of([self], [start], [fbs]))

    def _unseparated(self, rows: Layouts) -> tuple[FbsPath, np.ndarray, np.ndarray, np.ndarray]:
        path = FbsPath.towards(rows.start, rows.fbs, self.params)
        reach = model.radar_range(rows.gamma, rows.rcs, self.params)
        s_exit = path.exit_sphere(rows.ground, reach)
        capped = s_exit > 1.0
        # The start already beyond the radar range (gamma_fixed near 1): stay there; the audit reports C1.
        out_of_range = ~self.system.in_radar_range(model.row_norm(rows.start - rows.ground), reach)
        return path, np.where(capped, 1.0, s_exit), capped, out_of_range

    def place_layouts(self, rows: Layouts) -> list[Placement]:
        """Every UAV where its path leaves the sphere of radius R_m around its target (closed form)."""
        path, s, capped, out_of_range = self._unseparated(rows)
        yielded, unseparated = np.zeros(len(s), dtype=bool), [[] for _ in range(rows.count)]
        if self.options.separate:
            # Yield towards the start: the radar range keeps holding, only comms is lost.
            sep = separate(
                path,
                s,
                self.params.d_g_m,
                forward=False,
                method=self.name,
                advice=self.resource_advice,
                layouts=rows.count,
            )
            s, yielded, unseparated = sep.s, sep.yielded, rows.group(sep.unresolved)
        positions = path.points(s)
        return [
            Placement(
                s_k, q_k, True, {"capped_uavs": c, "yielded_uavs": y, "unseparated_uavs": u, "out_of_range_uavs": o}
            )
            for s_k, q_k, c, y, u, o in zip(
                rows.split(s),
                rows.split(positions),
                rows.indices(capped),
                rows.indices(yielded),
                unseparated,
                rows.indices(out_of_range),
                strict=True,
            )
        ]

    def _notes(self, placement: Placement, unresolved: list[int]) -> str:
        notes = super()._notes(placement, unresolved)
        capped = placement.info["capped_uavs"]
        if capped:
            notes += f"; UAVs {names(capped)} reach the path end below the FBS before their radar range (capped)"
        if placement.info["yielded_uavs"]:
            notes += f"; UAVs {names(placement.info['yielded_uavs'])} stop short to keep d_g from another UAV"
        if placement.info["out_of_range_uavs"]:
            notes += (
                f"; UAVs {names(placement.info['out_of_range_uavs'])} are out of radar range already at the start "
                "(lower gamma_fixed)"
            )
        return notes


__all__ = ["FROC", "FrocOptions"]
