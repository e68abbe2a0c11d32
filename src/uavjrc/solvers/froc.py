"""FROC, Fixed Radar Optimised Communications: the comms-first baseline (docs/baselines.md, docs/reference.md §4).

Each UAV, at ``gamma_fixed``, sits as far along its path towards the FBS as its radar reaches its target
(d_mn = R_m), or at the path end; the C3 repair yields towards the start.
"""

from __future__ import annotations

import numpy as np

from ..core import model
from ..core.channel import make_channel
from ..core.resources import BYTES_PER_PAIR, count_close_pairs, memory_limit
from ..scenario.scenario import Scenario
from . import register
from .common import Style
from .path import Layouts, PathBaseline, PathOptions, Placement
from .path_geometry import FbsPath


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

    remarks = (
        ("capped_uavs", "reach the path end below the FBS before their radar range (capped)"),
        ("yielded_uavs", "stop short to keep d_g from another UAV"),
        ("out_of_range_uavs", "are out of radar range already at the start (lower gamma_fixed)"),
    )

    @classmethod
    def estimate_bytes(cls, scenario: Scenario, options: FrocOptions) -> int:
        """Peak memory [bytes]: O(M) state, the history, and the UAV pairs of the first C3 repair round
        (all M (M - 1) / 2 where that fits in the memory limit, else counted on the first placement)."""
        need = super().estimate_bytes(scenario, options)
        if options.separate:
            m = scenario.n_targets
            bound = need + BYTES_PER_PAIR * (m * (m - 1) // 2)
            if bound <= memory_limit():
                return bound
            solver = cls(scenario, options, make_channel(None))
            solver.begin()
            path, s, _, _ = solver.unseparated(Layouts.of([solver]))
            need += BYTES_PER_PAIR * count_close_pairs(path.points(s), scenario.params.d_g_m)
        return need

    def unseparated(self, rows: Layouts) -> tuple[FbsPath, np.ndarray, np.ndarray, np.ndarray]:
        """The placement before the C3 repair: paths, path parameters, capped and out-of-range UAVs (masks)."""
        path = FbsPath.towards(rows.start, rows.fbs, self.params)
        reach = model.radar_range(rows.gamma, rows.rcs, self.params)
        s_exit = path.exit_sphere(rows.ground, reach)
        capped = s_exit > 1.0
        # The start already beyond the radar range (gamma_fixed near 1): stay there; the audit reports C1.
        out_of_range = ~self.system.in_radar_range(model.row_norm(rows.start - rows.ground), reach)
        return path, np.where(capped, 1.0, s_exit), capped, out_of_range

    def place_layouts(self, rows: Layouts) -> list[Placement]:
        """Every UAV where its path leaves the sphere of radius R_m around its target (closed form)."""
        path, s, capped, out_of_range = self.unseparated(rows)
        s, yielded, unseparated = self._separate(path, s, False, rows.count)
        return rows.placements(
            path,
            s,
            [True] * rows.count,
            capped_uavs=capped,
            yielded_uavs=yielded,
            unseparated_uavs=unseparated,
            out_of_range_uavs=out_of_range,
        )


__all__ = ["FROC", "FrocOptions"]
