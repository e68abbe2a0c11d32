"""A progress bar driven by a solver's ``callback=``: the solvers themselves never draw."""

from __future__ import annotations

import sys
from types import TracebackType
from typing import TYPE_CHECKING

from tqdm import tqdm

if TYPE_CHECKING:
    from ..solvers.common import Iterate


class ProgressBar:
    """``callback=`` that draws a tqdm bar on stderr: iterations done, and UAVs meeting R_min.

    Parameters
    ----------
    desc : str
        Bar label (e.g. the method).
    total : int, optional
        Most iterations; by default the first :class:`~uavjrc.solvers.common.Iterate`'s ``total``.
    enabled : bool, optional
        Draw the bar; by default only when stderr is a terminal (silent in pipes and CI).

    Use it as a context manager so that the bar is closed::

        with ProgressBar("djrc") as bar:
            solve(scenario, "djrc", callback=bar)
    """

    def __init__(self, desc: str, total: int | None = None, enabled: bool | None = None):
        self.desc, self.total = desc, total
        self.enabled = sys.stderr.isatty() if enabled is None else enabled
        self.bar: tqdm | None = None

    def __call__(self, it: Iterate) -> None:
        if not self.enabled:
            return
        if self.bar is None:
            total = self.total if self.total is not None else it.total
            self.bar = tqdm(total=total, desc=self.desc, unit="it", file=sys.stderr, leave=False)
        self.bar.set_postfix_str(f"{it.n_satisfied}/{len(it.gamma)} meet R_min", refresh=False)
        self.bar.update(it.iteration - self.bar.n)

    def close(self) -> None:
        if self.bar is not None:
            self.bar.close()
            self.bar = None

    def __enter__(self) -> ProgressBar:
        return self

    def __exit__(self, kind: type[BaseException] | None, value: BaseException | None, tb: TracebackType | None) -> None:
        self.close()


__all__ = ["ProgressBar"]
