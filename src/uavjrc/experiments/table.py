"""The sweep table (``fig4.csv``, ``fig5.csv``): its columns, exact text form and a typed reader.

Floats are written with ``repr``, which round-trips every double exactly, so
a CSV read back gives the very numbers that were computed; missing values
(e.g. a gap without an optimum) are empty cells.
"""

from __future__ import annotations

import csv
import io
import math
from collections.abc import Iterable, Mapping
from dataclasses import dataclass
from typing import Any

import numpy as np
from numpy.typing import NDArray

#: Column name -> type, in file order.
SWEEP_COLUMNS: dict[str, type] = {
    "method": str,
    "n_targets": int,
    "p_total_w": float,
    "seed": int,
    "status": str,
    "feasible": bool,
    "iterations": int,
    "eta_total_db": float,
    "min_snr_db": float,
    "rate_total_bps": float,
    "objective": float,
    "n_rate_satisfied": int,
    "gap_db": float,
    "elapsed_s": float,
}
#: Columns of ``fig6.csv`` (the noise sweep): those of the sweep tables plus delta_0 [W/Hz].
NOISE_COLUMNS: dict[str, type] = {**SWEEP_COLUMNS, "noise_psd_w_per_hz": float}


def format_cell(value: Any) -> str:
    """Exact text of one cell: ``repr`` for floats, ``True``/``False``, empty for ``None``."""
    if value is None:
        return ""
    if isinstance(value, bool | np.bool_):
        return "True" if value else "False"
    if isinstance(value, float | np.floating):
        return repr(float(value))
    return str(value)


def to_csv_text(rows: Iterable[Mapping[str, Any]], columns: Iterable[str]) -> str:
    """CSV text with a header; rows keep their given order."""
    names = list(columns)
    buf = io.StringIO()
    writer = csv.writer(buf, lineterminator="\n")
    writer.writerow(names)
    for row in rows:
        writer.writerow([format_cell(row.get(name)) for name in names])
    return buf.getvalue()


def _parse(text: str, kind: type) -> Any:
    if kind is bool:
        if text not in ("True", "False"):
            raise ValueError(f"expected True or False, got {text!r}")
        return text == "True"
    if kind is float:
        return math.nan if text == "" else float(text)
    return kind(text)


@dataclass(frozen=True)
class Table:
    """Columns of a sweep CSV as numpy arrays (floats, ints, bools, or object for text).

    Attributes
    ----------
    columns : dict of str to ndarray
        One array per column, all of the same length.
    """

    columns: dict[str, NDArray[Any]]

    @classmethod
    def from_csv_text(cls, text: str, schema: Mapping[str, type] = SWEEP_COLUMNS) -> Table:
        """Parse CSV text; every column of ``schema`` must be present (raises ``ValueError``)."""
        reader = csv.DictReader(io.StringIO(text))
        missing = [name for name in schema if name not in (reader.fieldnames or [])]
        if missing:
            raise ValueError(f"missing columns {missing}")
        values: dict[str, list[Any]] = {name: [] for name in schema}
        for line, row in enumerate(reader, start=2):
            for name, kind in schema.items():
                try:
                    values[name].append(_parse(row[name], kind))
                except (TypeError, ValueError) as exc:
                    raise ValueError(f"line {line}, column {name}: {exc}") from None
        dtypes = {str: object, int: np.int64, float: np.float64, bool: np.bool_}
        return cls({name: np.array(values[name], dtype=dtypes[kind]) for name, kind in schema.items()})

    @classmethod
    def from_rows(cls, rows: Iterable[Mapping[str, Any]], schema: Mapping[str, type] = SWEEP_COLUMNS) -> Table:
        """Build a table from row dictionaries (via the exact CSV text, so types match a file)."""
        return cls.from_csv_text(to_csv_text(rows, schema), schema)

    def __len__(self) -> int:
        return len(next(iter(self.columns.values()))) if self.columns else 0

    def __getitem__(self, name: str) -> NDArray[Any]:
        return self.columns[name]

    def where(self, mask: NDArray[np.bool_]) -> Table:
        """The rows where ``mask`` is true."""
        return Table({name: col[mask] for name, col in self.columns.items()})

    def methods(self) -> list[str]:
        """Methods in order of first appearance."""
        return list(dict.fromkeys(self.columns["method"].tolist()))
