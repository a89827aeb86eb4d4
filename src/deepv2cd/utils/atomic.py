"""Atomic writes: a reader sees the old file or the complete new one, never half of it.

Everything is written to a temporary name in the destination's own folder (same file system), then
moved into place with ``os.replace``, which is atomic on POSIX and Windows.
"""

from __future__ import annotations

import contextlib
import math
import os
import shutil
import tempfile
from collections.abc import Iterator
from pathlib import Path


def _start_time(pid: int) -> str:
    """The process's start time in clock ticks since boot (Linux), "0" where it cannot be read.

    With the pid it names one process: a pid reused by a later process has another start time.
    """
    try:
        with open(f"/proc/{pid}/stat") as f:
            return f.read().rsplit(")", 1)[1].split()[19]
    except (OSError, IndexError):
        return "0"


def _owner_tag() -> str:
    return f"{os.getpid()}-{_start_time(os.getpid())}"


def _owner_alive(tag: str) -> bool:
    """Whether the process that wrote ``tag`` (``pid-starttime``) still runs (unknown tags: yes)."""
    try:
        pid_text, start = tag.split("-", 1)
        pid = int(pid_text)
    except ValueError:
        return True
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    except PermissionError:  # someone else's process: it exists
        pass
    return start == "0" or _start_time(pid) in (start, "0")


def remove_stale_temporaries(path: str | os.PathLike) -> list[Path]:
    """Delete the temporary folders of :func:`atomic_directory` for ``path`` whose process is gone.

    A run killed with SIGKILL cannot clean up after itself; the next run on the same output does it.
    Folders of a process that still runs are never touched.

    Returns:
        The folders removed.
    """
    path = Path(path)
    prefix = f".{path.name}."
    removed = []
    if not path.parent.is_dir():
        return removed
    for entry in path.parent.iterdir():
        if not entry.name.startswith(prefix) or not entry.is_dir():
            continue
        rest = entry.name[len(prefix):]
        if rest == "old":
            if path.exists():  # a replace killed between its two renames: the new folder is complete
                shutil.rmtree(entry, ignore_errors=True)
                removed.append(entry)
            continue
        tag = rest.split(".", 1)[0]
        if "-" in tag and not _owner_alive(tag):
            shutil.rmtree(entry, ignore_errors=True)
            removed.append(entry)
    return removed


def _umask() -> int:
    mask = os.umask(0)
    os.umask(mask)
    return mask


@contextlib.contextmanager
def atomic_path(path: str | os.PathLike, suffix: str | None = None) -> Iterator[Path]:
    """Yield a temporary path beside ``path``; on success it replaces ``path``, on error it is removed.

    Args:
        path: the final file.
        suffix: suffix of the temporary name (default: ``path``'s own, so writers that pick a format
            from the extension, such as Pillow or matplotlib, still work).

    Example:
        >>> with atomic_path("out.png") as tmp:        # doctest: +SKIP
        ...     image.save(tmp)
    """
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(prefix=f".{path.name}.", suffix=path.suffix if suffix is None else suffix,
                               dir=path.parent)
    os.close(fd)
    tmp_path = Path(tmp)
    try:
        yield tmp_path
        # mkstemp creates 0600 files; give the result the permissions a plain open() would
        if tmp_path.exists():
            os.chmod(tmp_path, 0o666 & ~_umask())
        os.replace(tmp_path, path)
    except BaseException:
        tmp_path.unlink(missing_ok=True)
        raise


def atomic_write_bytes(path: str | os.PathLike, data: bytes) -> None:
    """Write ``data`` to ``path`` atomically."""
    with atomic_path(path) as tmp:
        with open(tmp, "wb") as f:
            f.write(data)
            f.flush()
            os.fsync(f.fileno())


def atomic_write_text(path: str | os.PathLike, text: str) -> None:
    """Write ``text`` (UTF-8) to ``path`` atomically."""
    atomic_write_bytes(path, text.encode("utf-8"))


@contextlib.contextmanager
def atomic_directory(path: str | os.PathLike, overwrite: bool = False) -> Iterator[Path]:
    """Build a whole output folder under a temporary name and move it into place at the end.

    If the body raises, the temporary folder is deleted and nothing appears at ``path``, so a
    failed run never leaves a folder that looks complete. The temporary name carries the process's
    id and start time; the temporary folders of killed runs (SIGKILL leaves no chance to clean up)
    are deleted when a later run starts on the same ``path`` (:func:`remove_stale_temporaries`).

    Args:
        path: the final folder.
        overwrite: replace an existing ``path`` (otherwise an existing non-empty folder is an error).

    Raises:
        FileExistsError: ``path`` exists, is not empty and ``overwrite`` is false.
    """
    path = Path(path)
    if path.exists() and not overwrite and (not path.is_dir() or any(path.iterdir())):
        raise FileExistsError(f"{path}: output folder exists and is not empty (choose another --out)")
    path.parent.mkdir(parents=True, exist_ok=True)
    remove_stale_temporaries(path)
    tmp = Path(tempfile.mkdtemp(prefix=f".{path.name}.{_owner_tag()}.", dir=path.parent))
    os.chmod(tmp, 0o777 & ~_umask())  # mkdtemp creates 0700 folders
    try:
        yield tmp
    except BaseException:
        shutil.rmtree(tmp, ignore_errors=True)
        raise
    if path.exists():
        old = path.with_name(f".{path.name}.old")
        shutil.rmtree(old, ignore_errors=True)
        os.replace(path, old)
        os.replace(tmp, path)
        shutil.rmtree(old, ignore_errors=True)
    else:
        os.replace(tmp, path)


def json_ready(value):
    """Replace non-finite floats (not valid JSON) by None, tuples by lists, tensors by lists."""
    if hasattr(value, "tolist") and not isinstance(value, (list, tuple)):  # tensors, arrays, numpy scalars
        value = value.tolist()
    if isinstance(value, dict):
        return {str(k): json_ready(v) for k, v in value.items()}
    if isinstance(value, (list, tuple)):
        return [json_ready(v) for v in value]
    if isinstance(value, float) and not math.isfinite(value):
        return None
    return value
