"""Files the project writes: one atomic-write helper for all of them, one lock for the output
folders of long jobs, and the per-user cache.

Every file is written to a unique temporary name beside its destination (so concurrent writers
never share a temp file), flushed and fsync'ed, renamed onto the destination, and the folder is
fsync'ed: a killed or crashed writer leaves the old file or the new one, never a torn one, and a
power cut after the rename keeps the new one. Temporary names are ``.<name>.<random>.tmp<ext>``
(the destination's extension last, for writers that pick a format by it: cv2, SB3);
:func:`remove_stale_temps` deletes those a killed run left behind.

An output folder (``eval-shield --out``, ``generate``'s ``OUT/KIND``, ``train``'s ``RUNS/NAME``,
a ``train-rl`` run) is written by one process at a time: :func:`locked_folder` holds an
exclusive ``flock`` on ``folder/.lock`` for the job, so a second run into the same folder fails at
once instead of interleaving its files with the first's (and deleting its temporary files). The
lock goes with its process: a killed run leaves none behind.

The cache (generated textures, the patched humanoid URDF) is a per-user folder, never a shared
``/tmp`` path: ``$VUNET_GYM_CACHE``, else ``$XDG_CACHE_HOME/vunet-gym``, else
``~/.cache/vunet-gym``, created with mode 0700. Readers verify what they read from it.
"""

from __future__ import annotations

import fcntl
import json
import os
import secrets
import stat
from collections.abc import Iterator
from contextlib import contextmanager
from pathlib import Path
from typing import IO, Any

_TEMP_MARK = ".tmp"


def _fsync_dir(folder: Path) -> None:
    try:
        fd = os.open(folder, os.O_RDONLY)
    except OSError:  # some file systems do not open folders; the rename is still atomic
        return
    try:
        os.fsync(fd)
    except OSError:
        pass
    finally:
        os.close(fd)


@contextmanager
def atomic_path(path: str | os.PathLike[str]) -> Iterator[Path]:
    """Yield a fresh temporary path beside ``path`` for a writer that takes a file name
    (h5py, torch.save, safetensors, cv2.imwrite, SB3); on a clean exit the file is fsync'ed and
    renamed onto ``path``, on an exception it is removed and ``path`` is left as it was."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    while True:  # created exclusively, mode 0666 less the umask (mkstemp's would be 0600)
        tmp = path.with_name(f".{path.stem}.{secrets.token_hex(4)}{_TEMP_MARK}{path.suffix}")
        try:
            os.close(os.open(tmp, os.O_WRONLY | os.O_CREAT | os.O_EXCL, 0o666))
            break
        except FileExistsError:
            continue
    mode = stat.S_IMODE(tmp.stat().st_mode)
    try:
        yield tmp
        if not tmp.is_file():
            raise FileNotFoundError(f"the writer of {path} left no file at {tmp}")
        os.chmod(tmp, mode)  # some writers (safetensors) recreate the file as 0600
        fd = os.open(tmp, os.O_RDONLY)
        try:
            os.fsync(fd)
        finally:
            os.close(fd)
        os.replace(tmp, path)
        _fsync_dir(path.parent)
    except BaseException:
        tmp.unlink(missing_ok=True)
        raise


@contextmanager
def atomic_open(path: str | os.PathLike[str], mode: str = "w", **kwargs: Any) -> Iterator[IO]:
    """``open(path, mode)`` that writes atomically (``mode`` "w" or "wb")."""
    if mode not in ("w", "wb"):
        raise ValueError(f"mode must be 'w' or 'wb', got {mode!r}")
    with atomic_path(path) as tmp, open(tmp, mode, **kwargs) as f:
        yield f
        f.flush()


def write_text(path: str | os.PathLike[str], text: str) -> None:
    """Write ``text`` (UTF-8) to ``path`` atomically."""
    with atomic_open(path, "w", encoding="utf-8") as f:
        f.write(text)


def write_json(path: str | os.PathLike[str], obj: Any, indent: int = 1) -> None:
    """Write ``obj`` as JSON to ``path`` atomically."""
    write_text(path, json.dumps(obj, indent=indent) + "\n")


class FolderInUse(RuntimeError):
    """Another process holds an output folder's lock (:func:`locked_folder`)."""


LOCK_FILE = ".lock"


@contextmanager
def locked_folder(folder: str | os.PathLike[str]) -> Iterator[Path]:
    """Create ``folder`` if needed and hold its lock (``folder/.lock``, module docstring) for
    the block; :class:`FolderInUse` at once if another process holds it."""
    folder = Path(folder)
    folder.mkdir(parents=True, exist_ok=True)
    with open(folder / LOCK_FILE, "w") as lock:
        try:
            fcntl.flock(lock, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except BlockingIOError:
            raise FolderInUse(f"{folder} is in use by another process (it holds "
                              f"{folder / LOCK_FILE}): let that run finish, or write into "
                              f"another folder") from None
        yield folder


def is_temp(name: str) -> bool:
    """Whether the file ``name`` is a temporary file of :func:`atomic_path`."""
    stem, _, ext = name.rpartition(".")
    return name.startswith(".") and (stem.endswith(_TEMP_MARK) or ext == _TEMP_MARK[1:])


def remove_stale_temps(folder: str | os.PathLike[str]) -> int:
    """Delete the temporary files a killed writer left in ``folder``; returns how many."""
    folder = Path(folder)
    removed = 0
    for entry in folder.iterdir() if folder.is_dir() else ():
        if entry.is_file() and is_temp(entry.name):
            entry.unlink(missing_ok=True)
            removed += 1
    return removed


def cache_dir(*parts: str) -> Path:
    """The per-user cache folder (module docstring), or a sub-folder of it, created if needed.

    Raises PermissionError if the folder is not this user's or others may write to it (a file
    there could be swapped under us), OSError if it cannot be created."""
    root = os.environ.get("VUNET_GYM_CACHE")
    if root is None:
        base = os.environ.get("XDG_CACHE_HOME") or os.path.join(os.path.expanduser("~"), ".cache")
        root = os.path.join(base, "vunet-gym")
    folder = Path(root, *parts)
    try:
        Path(root).mkdir(mode=0o700, parents=True, exist_ok=True)  # mode applies to the leaf
        folder.mkdir(mode=0o700, parents=True, exist_ok=True)
    except OSError as err:
        raise OSError(f"cannot create the vunet-gym cache folder {folder}: {err}; set "
                      "VUNET_GYM_CACHE to a folder you can write") from err
    info = Path(root).stat()
    if hasattr(os, "getuid") and info.st_uid != os.getuid():
        raise PermissionError(f"the vunet-gym cache folder {root} belongs to another user; set "
                              "VUNET_GYM_CACHE to a folder of your own")
    if info.st_mode & (stat.S_IWGRP | stat.S_IWOTH):
        raise PermissionError(f"the vunet-gym cache folder {root} is writable by others; "
                              f"chmod 700 it or set VUNET_GYM_CACHE to a private folder")
    return folder
