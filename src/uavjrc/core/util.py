"""Small helpers shared by the I/O layers: the one input reader and the one atomic writer.

Every input file (scenario TOML, result JSON, GeoJSON, CSV, a reproduction's
state) is read by :func:`read_bytes` / :func:`read_text`: at most
:func:`input_limit` bytes, in chunks (so SIGTERM is honoured between them),
from a regular file or a stream (a pipe, ``/dev/stdin``); a folder is
refused, and a stream that never ends (``/dev/zero``) stops at the limit.
Every output file is written by :func:`atomic_write_bytes`, which writes only
a regular file or a new name (never over a FIFO, device or socket). See
docs/hardening.md.
"""

from __future__ import annotations

import os
import re
import stat
import tempfile
from pathlib import Path

from .errors import InputError

#: Largest input file read by default [bytes]: four times the 57 MB TOML of the largest
#: ``scenario random`` (10^6 targets), far below what parsing it costs in memory.
DEFAULT_INPUT_LIMIT_BYTES = 256 * 2**20
INPUT_LIMIT_ENV = "UAVJRC_INPUT_LIMIT"
#: Bytes read per system call: between two calls a pending signal (SIGTERM) is handled.
_CHUNK_BYTES = 1 << 20
_UNITS = {"": 1, "K": 2**10, "M": 2**20, "G": 2**30, "T": 2**40}
_SIZE = re.compile(r"\s*(\d+(?:\.\d+)?)\s*([KMGT]?)(?:I?B)?\s*", re.IGNORECASE)


def parse_size(text: str, source: str) -> int:
    """``"8GiB"``, ``"500M"``, ``"1024"`` -> bytes; :class:`InputError` naming ``source`` otherwise."""
    match = _SIZE.fullmatch(text)
    if match is None or float(match.group(1)) <= 0:
        raise InputError(f"must be a size such as 4GiB or 500M, got {text[:40]!r}", source)
    return int(float(match.group(1)) * _UNITS[match.group(2).upper()])


def input_limit() -> int:
    """Largest input file [bytes]: ``UAVJRC_INPUT_LIMIT`` if set, else 256 MiB."""
    text = os.environ.get(INPUT_LIMIT_ENV)
    return parse_size(text, INPUT_LIMIT_ENV) if text else DEFAULT_INPUT_LIMIT_BYTES


def _mib(n: int) -> str:
    return f"{n / 2**20:.4g} MiB"


def read_bytes(path: str | Path, limit: int | None = None) -> bytes:
    """The bytes of an input file, at most ``limit`` (default :func:`input_limit`) of them.

    A regular file larger than the limit is refused from its size, before
    reading; a stream (pipe, character device) is read in chunks of 1 MiB
    until its end or until it passes the limit. A blocked or long read is
    interrupted by SIGTERM like any other work.

    Raises
    ------
    InputError
        Naming the file: it cannot be opened, is a folder, or is over the limit.
    """
    source = str(path)
    limit = input_limit() if limit is None else limit
    try:
        fd = os.open(path, os.O_RDONLY | getattr(os, "O_CLOEXEC", 0))
    except OSError as exc:
        raise InputError(f"cannot read file ({exc.strerror or exc})", source) from None
    try:
        mode = os.fstat(fd)
        if stat.S_ISDIR(mode.st_mode):
            raise InputError("cannot read file (it is a folder)", source)
        if stat.S_ISREG(mode.st_mode) and mode.st_size > limit:
            raise _too_large(source, limit, f"{_mib(mode.st_size)}")
        chunks, total = [], 0
        while True:
            try:
                chunk = os.read(fd, min(_CHUNK_BYTES, limit + 1 - total))
            except OSError as exc:
                raise InputError(f"cannot read file ({exc.strerror or exc})", source) from None
            if not chunk:
                return b"".join(chunks)
            chunks.append(chunk)
            total += len(chunk)
            if total > limit:
                raise _too_large(source, limit, "a stream that goes on")
    finally:
        os.close(fd)


def _too_large(source: str, limit: int, what: str) -> InputError:
    return InputError(
        f"is larger than the input limit of {_mib(limit)} ({what}); "
        f"raise it with {INPUT_LIMIT_ENV}=1GiB if the file is meant to be this big",
        source,
    )


def read_text(path: str | Path, encoding: str = "utf-8", limit: int | None = None) -> str:
    """The text of an input file (:func:`read_bytes`); :class:`InputError` naming the file if it is not text."""
    data = read_bytes(path, limit)
    try:
        return data.decode(encoding)
    except UnicodeDecodeError:
        raise InputError("is not UTF-8 text", str(path)) from None


#: What a non-regular file is called in messages, by its ``stat`` test.
_KINDS = (
    (stat.S_ISFIFO, "a FIFO (named pipe)"),
    (stat.S_ISCHR, "a character device"),
    (stat.S_ISBLK, "a block device"),
    (stat.S_ISSOCK, "a socket"),
    (stat.S_ISDIR, "a folder"),
)


def output_problem(path: str | Path) -> str | None:
    """Why ``path`` cannot be an output file, or ``None``: it must be a regular file or not exist.

    A symbolic link is judged by what it points to.
    """
    try:
        mode = os.stat(path).st_mode
    except OSError:  # absent (a new name), or a problem the write itself will name
        return None
    if stat.S_ISREG(mode):
        return None
    kind = next((name for test, name in _KINDS if test(mode)), "not a regular file")
    return f"is {kind}, not a regular file; give the name of a file to write"


def check_output_file(path: str | Path, field: str | None = None) -> None:
    """Refuse an output path that exists and is not a regular file (:func:`output_problem`)."""
    problem = output_problem(path)
    if problem is not None:
        raise InputError(problem, str(path), field)


def _umask() -> int:
    mask = os.umask(0)
    os.umask(mask)
    return mask


def atomic_write_bytes(path: Path, data: bytes, *, sync: bool = True) -> None:
    """Write ``data`` to ``path`` so that readers see the old file or the whole new one.

    The data goes to a temporary file in the same folder, is flushed to disk
    (unless ``sync`` is false), given the usual permissions (0666 less the
    umask, not mkstemp's 0600) and renamed over ``path`` (an atomic operation
    on POSIX). The rename alone makes the write atomic for a killed process;
    the flush guards against a power loss, and can be skipped for a file whose
    reader checks its own integrity (a reproduction part, which carries a
    checksum). The folder must exist.

    ``path`` must be a regular file or a new name: an existing FIFO, device
    or socket is refused (:class:`InputError` naming it), since a rename
    would replace the device node and a write to it would never be atomic.
    """
    path = Path(path)
    check_output_file(path)
    try:
        fd, tmp = tempfile.mkstemp(dir=path.parent, prefix=f".{_short_name(path.name)}.", suffix=".tmp")
    except OSError as exc:  # name the target, not the temporary file
        raise type(exc)(exc.errno, exc.strerror, os.fspath(path)) from None
    try:
        with os.fdopen(fd, "wb") as fh:
            fh.write(data)
            if sync:
                fh.flush()
                os.fsync(fh.fileno())
        os.chmod(tmp, 0o666 & ~_umask())
        os.replace(tmp, path)
    except OSError as exc:
        Path(tmp).unlink(missing_ok=True)
        raise type(exc)(exc.errno, exc.strerror, os.fspath(path)) from None
    except BaseException:
        Path(tmp).unlink(missing_ok=True)
        raise


#: Longest file-name stem of a temporary file [bytes]: with the dot, mkstemp's 8 random
#: characters and ``.tmp`` it stays far below the usual 255-byte limit of a name.
_TEMP_STEM_BYTES = 200


def _short_name(name: str) -> str:
    """``name`` cut to at most :data:`_TEMP_STEM_BYTES` bytes, for a temporary name.

    A cut through a multi-byte character leaves raw bytes, which a POSIX
    file name may hold (``fsdecode`` keeps them as surrogate escapes).
    """
    encoded = os.fsencode(name)
    return name if len(encoded) <= _TEMP_STEM_BYTES else os.fsdecode(encoded[:_TEMP_STEM_BYTES])


def atomic_write_text(path: Path, text: str, *, sync: bool = True) -> None:
    """:func:`atomic_write_bytes` for UTF-8 text."""
    atomic_write_bytes(Path(path), text.encode("utf-8"), sync=sync)
