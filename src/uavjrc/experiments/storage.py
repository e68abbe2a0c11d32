"""Storage of a reproduction: run configuration, one part file per finished job, final outputs.

Layout of the output folder::

    manifest.json        every name a run may write here: the folder is reproduce's own
    config.json          what determines the numbers (seeds, grids, methods, code)
    parts/<key>.json     one finished job each, written atomically as it finishes
    .lock                held (flock) while a run uses the folder

A run uses a folder that is new, empty, or holds a ``manifest.json`` listing
every name in it (and the temporary files of those names); anything else
holds files reproduce did not write, and is refused before anything is
deleted or overwritten. The manifest is written (with the names this run may
write) before anything else.

Every write is temp file + ``os.replace``, so a reader sees the old file or
the whole new one, never half of one, even after ``kill -9``. Temporary files
left by a killed run are deleted on the next start, and each part is
validated against its job and the configuration before it is trusted (strict
JSON, a SHA-256 checksum of its content, finite figures); an invalid part is
deleted and recomputed. Whenever ``config.json`` is written anew, the outputs
of the previous run are deleted first, so the outputs never describe another
configuration than ``config.json``.
"""

from __future__ import annotations

import contextlib
import hashlib
import json
import math
from collections.abc import Iterator, Sequence
from pathlib import Path
from typing import Any

import numpy as np

from ..core.errors import InputError
from ..core.util import atomic_write_text, read_text
from .definitions import ConvergenceTask, Job, Task

PART_FORMAT = 1
CONFIG_FILE = "config.json"
PARTS_DIR = "parts"
LOCK_FILE = ".lock"
MANIFEST_FILE = "manifest.json"
MANIFEST_FORMAT = 1
_MANIFEST_WRITER = "uavjrc reproduce"
#: Largest state file (manifest, configuration) read back [bytes]; a part is capped at the input limit.
_STATE_LIMIT_BYTES = 16 * 2**20
_ROW_TYPES: dict[str, tuple[type, ...]] = {
    "method": (str,),
    "status": (str,),
    "feasible": (bool,),
    "iterations": (int,),
    "eta_total_db": (float,),
    "min_snr_db": (float,),
    "rate_total_bps": (float,),
    "objective": (float,),
    "n_rate_satisfied": (int,),
    "elapsed_s": (float,),
}


def dumps(data: Any) -> str:
    """Canonical JSON (sorted keys; floats by ``repr``, so they read back exactly)."""
    return json.dumps(data, sort_keys=True, indent=1, default=_jsonable)


def config_id(config: dict[str, Any]) -> str:
    """Short hash of a configuration record, stamped into every part."""
    return hashlib.sha256(dumps(config).encode()).hexdigest()[:16]


class RunStore:
    """The output folder of one reproduction.

    Parameters
    ----------
    root : Path
        The ``--out`` folder.
    """

    def __init__(self, root: Path, outputs: Sequence[str] = ()) -> None:
        self.root = Path(root)
        self.parts = self.root / PARTS_DIR
        self.outputs = tuple(outputs)  # names of the files a run writes into root (deleted with its config)
        self._config_id = ""

    # --- session -------------------------------------------------------------------
    @contextlib.contextmanager
    def session(self, config: dict[str, Any], fresh: bool = False) -> Iterator[RunStore]:
        """Lock the folder, check or record ``config``, and clear temp files of killed runs.

        Parameters
        ----------
        config : dict
            The configuration record (see ``config.json``).
        fresh : bool
            Discard the folder's parts and recorded configuration first, whatever they were.

        Raises
        ------
        InputError
            If another run holds the folder, or it holds parts of a different configuration.
        """
        if self.root.exists() and not self.root.is_dir():
            raise InputError("exists and is not a folder", str(self.root))
        self._claim()
        self.parts.mkdir(parents=True, exist_ok=True)
        with _locked(self.root / LOCK_FILE):
            if fresh:
                self._discard()
            self._check_config(config)
            self._config_id = config_id(config)
            self._remove_temp_files()
            yield self

    # --- ownership -----------------------------------------------------------------
    def own_names(self) -> set[str]:
        """Every name this run may create in the folder (the manifest's content)."""
        return {MANIFEST_FILE, CONFIG_FILE, PARTS_DIR, LOCK_FILE, *self.outputs}

    def _claim(self) -> None:
        """Refuse a folder holding names no manifest lists; then record this run's names in the manifest.

        Raises
        ------
        InputError
            Naming the folder and the first foreign names, before anything is deleted or written.
        """
        listed: set[str] = set()
        if self.root.is_dir():
            listed = self._read_manifest()
            allowed = listed | {MANIFEST_FILE}  # and a manifest's temporary file left by a killed first write
            foreign = sorted(n for n in (p.name for p in self.root.iterdir()) if not _listed(n, allowed))
            if foreign:
                shown = ", ".join(foreign[:3]) + (f" and {len(foreign) - 3} more" if len(foreign) > 3 else "")
                raise InputError(
                    f"holds files that uavjrc reproduce did not write ({shown}); it writes only into a new or "
                    f"empty folder or one of its own (with its {MANIFEST_FILE}), so that it never deletes or "
                    "overwrites other files: use another --out",
                    str(self.root),
                    "--out",
                )
        else:
            self.root.mkdir(parents=True)
        names = sorted(listed | self.own_names())
        if names != sorted(listed) or not (self.root / MANIFEST_FILE).is_file():
            record = {"format": MANIFEST_FORMAT, "written_by": _MANIFEST_WRITER, "files": names}
            atomic_write_text(self.root / MANIFEST_FILE, dumps(record) + "\n")

    def _read_manifest(self) -> set[str]:
        """The names the folder's manifest lists: none without a manifest, except in a run folder
        written before manifests existed (its ``config.json`` a run record), which is adopted."""
        path = self.root / MANIFEST_FILE
        if not path.exists() and not path.is_symlink():
            return self.own_names() if _is_run_record(self.root / CONFIG_FILE) else set()
        data = read_state(path)
        files = data.get("files") if isinstance(data, dict) else None
        if (
            not isinstance(data, dict)
            or data.get("written_by") != _MANIFEST_WRITER
            or not isinstance(files, list)
            or not all(isinstance(n, str) and n and "/" not in n for n in files)
        ):
            raise InputError(
                f"is not the manifest of uavjrc reproduce (an object with written_by {_MANIFEST_WRITER!r} and "
                "files, a list of names); this folder is not one of its runs: use another --out",
                str(path),
            )
        return set(files)

    def _check_config(self, config: dict[str, Any]) -> None:
        path = self.root / CONFIG_FILE
        if not path.exists():
            if any(self.parts.glob("*.json")):
                raise InputError(
                    f"holds parts but no {CONFIG_FILE}, so their configuration is unknown; "
                    "use another --out, or --fresh to discard them",
                    str(self.root),
                )
            self._remove_outputs()  # left by a run whose config.json is gone: they would disagree
            atomic_write_text(path, dumps(config) + "\n")
            return
        recorded = read_state(path)
        if recorded != config:
            raise InputError(
                f"this folder holds a run with a different configuration ({describe_difference(recorded, config)}); "
                "use another --out, or --fresh to discard its parts",
                str(path),
            )

    def _discard(self) -> None:
        # Outputs first: a run killed in here leaves the old config with fewer parts (resumable), never
        # old outputs beside a new configuration.
        self._remove_outputs()
        for part in self.parts.glob("*.json"):
            _unlink_file(part)
        (self.root / CONFIG_FILE).unlink(missing_ok=True)

    def _remove_outputs(self) -> None:
        for name in self.outputs:
            _unlink_file(self.root / name)

    def _remove_temp_files(self) -> None:
        # Safe: the lock guarantees no live writer; a temp file is always an abandoned write.
        for folder in (self.root, self.parts):
            for tmp in folder.glob(".*.tmp"):
                _unlink_file(tmp)

    # --- parts ---------------------------------------------------------------------
    def part_path(self, job: Job) -> Path:
        return self.parts / f"{job.key}.json"

    def save(self, job: Job, payload: dict[str, Any]) -> None:
        """Store a finished job atomically (not flushed to disk one by one: a torn part fails its checksum)."""
        record = {"format": PART_FORMAT, "config_id": self._config_id, **payload}
        record["checksum"] = checksum(record)
        atomic_write_text(self.part_path(job), dumps(record) + "\n", sync=False)

    def load(self, jobs: Sequence[Job], code: str) -> tuple[dict[str, dict[str, Any]], int]:
        """Read every valid part of ``jobs``; delete invalid ones so they are recomputed.

        Returns
        -------
        done : dict
            Job key -> payload of every job whose part is valid.
        discarded : int
            Number of invalid parts deleted.
        """
        done: dict[str, dict[str, Any]] = {}
        discarded = 0
        # Before deleting anything: a part name taken by a folder (or other non-file) is the user's.
        for job in jobs:
            path = self.part_path(job)
            if path.exists() and not path.is_file():
                raise InputError(
                    "is not a regular file where a part file belongs; move it away and run again", str(path)
                )
        for job in jobs:
            path = self.part_path(job)
            if not path.exists():
                continue
            payload = self._read_part(path)
            if payload is not None and part_problem(payload, job, code, self._config_id) is None:
                done[job.key] = payload
            else:
                path.unlink(missing_ok=True)
                discarded += 1
        return done, discarded

    @staticmethod
    def _read_part(path: Path) -> dict[str, Any] | None:
        """The part's record if it is strict JSON (no NaN) and matches its checksum, else ``None``."""
        try:
            data = json.loads(read_text(path), parse_constant=_non_finite)
        except (ValueError, RecursionError):  # InputError (unreadable, over the input limit) is a ValueError
            return None
        if not isinstance(data, dict):
            return None
        stored = data.pop("checksum", None)
        return data if stored == checksum(data) else None


def _is_run_record(path: Path) -> bool:
    """Whether ``path`` (a ``config.json``) holds a record reproduce writes: format, run and a code fingerprint."""
    try:
        data = read_state(path) if path.is_file() else None
    except InputError:  # not JSON, too large: not one of reproduce's
        return False
    return (
        isinstance(data, dict)
        and set(data) == {"format", "run", "code"}
        and isinstance(data["run"], dict)
        and isinstance(data["code"], str)
        and len(data["code"]) == 64
    )


def _listed(name: str, listed: set[str]) -> bool:
    """Whether ``name`` is in the manifest, or the temporary file of a name that is (``.fig4.csv.k3j9x2.tmp``)."""
    if name in listed:
        return True
    stem = name[1:].removesuffix(".tmp").rpartition(".")[0] if name.startswith(".") and name.endswith(".tmp") else ""
    return stem in listed


def read_state(path: Path) -> Any:
    """A state file of the folder (manifest, configuration) as JSON: a regular file of at most 16 MiB.

    Raises
    ------
    InputError
        Naming the file when it is not a regular file, too large, or not JSON.
    """
    if not path.is_file():
        raise InputError("is not a regular file; this folder is not a run of uavjrc reproduce", str(path))
    try:
        return json.loads(read_text(path, limit=_STATE_LIMIT_BYTES))
    except (json.JSONDecodeError, RecursionError) as exc:
        raise InputError(f"unreadable ({exc})", str(path)) from None


def checksum(record: dict[str, Any]) -> str:
    """SHA-256 of a part's canonical JSON without its ``checksum`` field."""
    return hashlib.sha256(dumps({k: v for k, v in record.items() if k != "checksum"}).encode()).hexdigest()


def _non_finite(constant: str) -> float:
    # Only eta_total_db may be -inf (every UAV on comms); it is checked per field below.
    if constant == "-Infinity":
        return -math.inf
    raise ValueError(f"{constant} in a part file")


def _unlink_file(path: Path) -> None:
    if path.is_file() or path.is_symlink():
        path.unlink()


def part_problem(payload: dict[str, Any], job: Job, code: str, cid: str | None = None) -> str | None:
    """What is wrong with a part (or a fresh payload) for ``job``, or ``None`` if it is sound.

    Parameters
    ----------
    payload : dict
        The part's content.
    job : Task or ConvergenceTask
        The job it should answer.
    code : str
        Expected :func:`~.tasks.code_fingerprint`.
    cid : str, optional
        Expected configuration id (checked for stored parts only).
    """
    if cid is not None and (payload.get("format") != PART_FORMAT or payload.get("config_id") != cid):
        return "written under another configuration or format"
    if payload.get("task") != job.to_dict():
        return "answers another task"
    if payload.get("code") != code:
        return "computed by different code or numeric libraries"
    if isinstance(job, ConvergenceTask):
        result = payload.get("result")
        ok = isinstance(result, dict) and all(k in result for k in ("history", "targets", "uavs", "fbs", "params"))
        return None if ok else "has no usable result"
    return _rows_problem(payload.get("rows"), job)


def _rows_problem(rows: Any, task: Task) -> str | None:
    if not isinstance(rows, list) or [r.get("method") if isinstance(r, dict) else None for r in rows] != list(
        task.methods
    ):
        return "does not hold one row per method"
    for row in rows:
        for name, kinds in _ROW_TYPES.items():
            value = row.get(name)
            # bool is an int subclass; an int where a float belongs would not round-trip as repr(float)
            if isinstance(value, bool) != (kinds == (bool,)) or not isinstance(value, kinds):
                return f"has a bad {name!r}"
        finite = ("rate_total_bps", "objective", "elapsed_s")
        if not all(math.isfinite(row[name]) for name in finite) or row["elapsed_s"] < 0 or row["objective"] < 0:
            return "has an impossible value"
        if (
            any(math.isnan(row[k]) or row[k] == math.inf for k in ("eta_total_db", "min_snr_db"))
            or row["iterations"] < 0
        ):
            return "has an impossible value"
    return None


def describe_difference(recorded: dict[str, Any], asked: dict[str, Any]) -> str:
    """Name the fields that differ, e.g. ``seeds: 10 recorded, 100 asked``."""
    rec_run, ask_run = recorded.get("run", {}), asked.get("run", {})
    diffs = [
        f"{name}: {rec_run.get(name)!r} recorded, {ask_run.get(name)!r} asked"
        for name in sorted(set(rec_run) | set(ask_run))
        if rec_run.get(name) != ask_run.get(name)
    ]
    for name in sorted(set(recorded) | set(asked)):
        if name != "run" and recorded.get(name) != asked.get(name):
            diffs.append("model/solver code or numeric libraries changed" if name == "code" else f"{name} differs")
    return "; ".join(diffs) or "unreadable record"


@contextlib.contextmanager
def _locked(path: Path) -> Iterator[None]:
    """Exclusive advisory lock on ``path``; released by the OS even on ``kill -9``."""
    try:
        import fcntl
    except ImportError:  # Windows: no flock; concurrent runs in one folder are then the user's care
        yield
        return
    with open(path, "a+") as fh:
        try:
            fcntl.flock(fh.fileno(), fcntl.LOCK_EX | fcntl.LOCK_NB)
        except BlockingIOError:
            raise InputError("another reproduce run is using this folder", str(path.parent)) from None
        try:
            yield
        finally:
            fcntl.flock(fh.fileno(), fcntl.LOCK_UN)


def _jsonable(value: Any) -> Any:
    if isinstance(value, np.generic):
        return value.item()
    if isinstance(value, np.ndarray):
        return value.tolist()
    if isinstance(value, tuple | set):
        return list(value)
    raise TypeError(f"cannot serialise {type(value).__name__}")
