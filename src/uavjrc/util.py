"""Small helpers shared by the I/O layers."""

from __future__ import annotations

import os
import tempfile
from pathlib import Path

from .errors import InputError


def read_text(path: str | Path, encoding: str = "utf-8") -> str:
    """The text of an input file; :class:`InputError` naming the file if it cannot be read or decoded."""
    try:
        return Path(path).read_text(encoding=encoding)
    except OSError as exc:
        raise InputError(f"cannot read file ({exc.strerror or exc})", str(path)) from None
    except UnicodeDecodeError:
        raise InputError("is not UTF-8 text", str(path)) from None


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
    """
    path = Path(path)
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
