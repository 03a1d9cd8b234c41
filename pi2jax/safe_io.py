"""Files inside a run directory, opened so that the directory cannot be turned against its user.

A run directory may come from anywhere (a colleague's tarball, a shared scratch disk), so
nothing in it is trusted to point where its name says: every file the tools open there is
opened with ``O_NOFOLLOW`` (a symlink is refused, naming it), must be a regular file (not a
FIFO, a device or a directory), and is read with a size bound. Writes go to a fresh
temporary file (``O_EXCL``, never an existing path) that is renamed into place; a rename
replaces a symlink itself, never its target. Nothing here writes, truncates, renames or
removes anything outside the directory it is given.
"""

from __future__ import annotations

import errno
import os
import re
import stat

__all__ = [
    "UnsafePath",
    "check_entry",
    "open_file",
    "read_bytes",
    "write_atomic",
    "write_atomic_all",
    "check_outputs",
    "failure",
    "ensure_dir",
    "remove_stale_temporaries",
]

TMP_SUFFIX = re.compile(r"^(?P<name>.+)\.tmp-(?P<pid>\d+)$")


class UnsafePath(OSError):
    """A path inside a run directory is a symlink, or not the kind of entry it must be."""


def _describe(mode: int) -> str:
    if stat.S_ISLNK(mode):
        return "a symbolic link"
    if stat.S_ISDIR(mode):
        return "a directory"
    if stat.S_ISFIFO(mode):
        return "a named pipe"
    if stat.S_ISCHR(mode) or stat.S_ISBLK(mode):
        return "a device"
    if stat.S_ISSOCK(mode):
        return "a socket"
    if stat.S_ISREG(mode):
        return "a regular file"
    return "not a regular file"


def check_entry(path: str | os.PathLike, kind: str = "file") -> bool:
    """Whether ``path`` exists, refusing it if it is a symlink or not of ``kind``.

    Args:
        path: an entry of a run directory.
        kind: ``"file"`` (a regular file) or ``"dir"``.

    Returns:
        True if it exists (and is of ``kind``), False if it does not exist.

    Raises:
        UnsafePath: it is a symlink, or of another kind (the message names it).
    """
    path = os.fspath(path)
    try:
        mode = os.lstat(path).st_mode
    except FileNotFoundError:
        return False
    ok = stat.S_ISDIR(mode) if kind == "dir" else stat.S_ISREG(mode)
    if stat.S_ISLNK(mode) or not ok:
        want = "a directory" if kind == "dir" else "a regular file"
        raise UnsafePath(errno.EINVAL, f"{path} is {_describe(mode)}, not {want}; refusing to use it")
    return True


def open_file(path: str | os.PathLike, flags: int = os.O_RDONLY, mode: int = 0o644) -> int:
    """``os.open`` without following a symlink in the last component; a regular file only.

    Returns:
        The file descriptor.

    Raises:
        UnsafePath: ``path`` is a symlink or not a regular file.
        OSError: as ``os.open`` (missing, no permission, ...).
    """
    path = os.fspath(path)
    try:
        fd = os.open(path, flags | os.O_NOFOLLOW | os.O_CLOEXEC | getattr(os, "O_NONBLOCK", 0), mode)
    except OSError as e:
        if e.errno == errno.ELOOP:
            raise UnsafePath(errno.ELOOP, f"{path} is a symbolic link; refusing to follow it") from None
        if e.errno == errno.ENXIO:  # a FIFO opened for writing without a reader
            raise UnsafePath(errno.ENXIO, f"{path} is a named pipe, not a regular file; refusing to use it") from None
        raise
    st = os.fstat(fd)
    if not stat.S_ISREG(st.st_mode):
        os.close(fd)
        raise UnsafePath(errno.EINVAL, f"{path} is {_describe(st.st_mode)}, not a regular file; refusing to use it")
    if getattr(os, "O_NONBLOCK", 0):  # only there so that opening a FIFO cannot hang
        os.set_blocking(fd, True)
    return fd


def read_bytes(path: str | os.PathLike, limit: int) -> bytes:
    """The whole of a regular file of at most ``limit`` bytes.

    Raises:
        UnsafePath: a symlink or not a regular file.
        OSError: larger than ``limit`` (``EFBIG``, naming the sizes), or as ``os.open``.
    """
    fd = open_file(path)
    try:
        size = os.fstat(fd).st_size
        if size > limit:
            raise OSError(errno.EFBIG, f"{os.fspath(path)} holds {size} bytes, more than the {limit} it can hold")
        chunks, total = [], 0
        while total <= limit:
            chunk = os.read(fd, min(1 << 20, limit + 1 - total))
            if not chunk:
                break
            chunks.append(chunk)
            total += len(chunk)
        if total > limit:  # grew while being read
            raise OSError(errno.EFBIG, f"{os.fspath(path)} holds more than the {limit} bytes it can hold")
        return b"".join(chunks)
    finally:
        os.close(fd)


def _fresh_temporary(path: str) -> tuple[str, int]:
    tmp = f"{path}.tmp-{os.getpid()}"
    try:
        os.unlink(tmp)  # a leftover of this PID (or a planted link): unlink never follows
    except FileNotFoundError:
        pass
    except IsADirectoryError:
        raise UnsafePath(errno.EISDIR, f"{tmp} is a directory; remove it to write {path}") from None
    return tmp, os.open(tmp, os.O_WRONLY | os.O_CREAT | os.O_EXCL | os.O_NOFOLLOW | os.O_CLOEXEC, 0o644)


def write_atomic(path: str | os.PathLike, data: str | bytes) -> None:
    """Write a file so that it is either the old or the complete new one, even after a kill.

    The data go to a new ``<path>.tmp-<pid>`` (created exclusively, so no existing file or
    link is written through), are synced, and renamed over ``path``.

    Raises:
        UnsafePath: ``path`` is a directory (or its temporary name is one).
        OSError: the write failed (no space, read-only, file-size limit, ...).
    """
    path = os.fspath(path)
    if os.path.isdir(path) and not os.path.islink(path):
        raise UnsafePath(errno.EISDIR, f"{path} is a directory, not a regular file; refusing to replace it")
    tmp, fd = _fresh_temporary(path)
    try:
        with os.fdopen(fd, "wb") as f:
            f.write(data.encode() if isinstance(data, str) else data)
            f.flush()
            os.fsync(f.fileno())
        os.replace(tmp, path)
    except BaseException:
        try:
            os.unlink(tmp)
        except OSError:
            pass
        raise


def write_atomic_all(files) -> None:
    """:func:`write_atomic` for several files that belong together (a report's JSON and CSV):
    every one is written to its temporary first, and they are renamed into place only once
    all are complete, so a failure (no space, file-size limit) leaves every file as it was.

    Args:
        files: ``(path, data)`` pairs.

    Raises:
        UnsafePath: a path is a directory (or its temporary name is one).
        OSError: a write failed; its ``filename`` is the file that could not be written.
    """
    staged = []
    try:
        for path, data in files:
            path = os.fspath(path)
            if os.path.isdir(path) and not os.path.islink(path):
                raise UnsafePath(errno.EISDIR, f"{path} is a directory, not a regular file; refusing to replace it")
            try:
                tmp, fd = _fresh_temporary(path)
            except UnsafePath:
                raise
            except OSError as e:
                e.filename, e.filename2 = path, None
                raise
            staged.append((tmp, path))
            try:
                with os.fdopen(fd, "wb") as f:
                    f.write(data.encode() if isinstance(data, str) else data)
                    f.flush()
                    os.fsync(f.fileno())
            except OSError as e:
                e.filename, e.filename2 = path, None
                raise
        for tmp, path in staged:
            os.replace(tmp, path)
    except BaseException:
        for tmp, _ in staged:
            try:
                os.unlink(tmp)
            except OSError:
                pass
        raise


def check_outputs(directory: str | os.PathLike, names) -> None:
    """Refuse, before anything is computed, what would keep a command from writing the
    files ``names`` into ``directory`` (created if missing) with :func:`write_atomic`: a
    link or an entry of another kind where the directory or a file belongs, or a directory
    (the parent, if it is missing) that cannot be written. Nothing is written.

    Raises:
        UnsafePath: a link, or an entry of the wrong kind (named).
        OSError: no permission, or a read-only file system (``filename``: the directory).
    """
    directory = os.fspath(directory)
    where = directory if check_entry(directory, "dir") else os.path.dirname(directory)
    for name in names:
        check_entry(os.path.join(directory, name), "file")
    try:
        read_only = bool(os.statvfs(where).f_flag & os.ST_RDONLY)
    except OSError:
        read_only = False
    if read_only:
        raise OSError(errno.EROFS, "Read-only file system", where)
    if not os.access(where, os.W_OK | os.X_OK):  # also an immutable directory, for root
        raise OSError(errno.EACCES, "no permission to write in it", where)


def failure(e: OSError) -> str:
    """An I/O failure in words, naming the file: ``cannot write PATH: No space left on device``."""
    what = e.strerror or " ".join(str(e).split()) or type(e).__name__
    if e.errno == errno.EFBIG and "limit" not in what:
        what += " (the file-size limit: ulimit -f)"
    where = os.fsdecode(e.filename) if isinstance(e.filename, (str, bytes)) else None
    return f"cannot write {where}: {what}" if where else what


def ensure_dir(path: str | os.PathLike) -> str:
    """Create directory ``path`` (one level) unless it exists as a real directory.

    Raises:
        UnsafePath: it exists as a symlink or a file.
    """
    path = os.fspath(path)
    if not check_entry(path, "dir"):
        try:
            os.mkdir(path)
        except FileExistsError:
            check_entry(path, "dir")  # made meanwhile: still no link
    return path


def _pid_alive(pid: int) -> bool:
    if pid == os.getpid():
        return False  # ours from an earlier attempt in this process: nothing writes it now
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    except PermissionError:
        return True
    return True


def remove_stale_temporaries(directory: str | os.PathLike) -> list[str]:
    """Remove ``NAME.tmp-PID`` files (or links) left in ``directory`` by writers that died.

    Only entries of ``directory`` itself are touched; a link is unlinked, never followed.

    Returns:
        The names removed.
    """
    removed = []
    for name in sorted(os.listdir(directory)):
        m = TMP_SUFFIX.match(name)
        if m is None or _pid_alive(int(m["pid"])):
            continue
        path = os.path.join(directory, name)
        try:
            if stat.S_ISDIR(os.lstat(path).st_mode):
                continue
            os.unlink(path)
            removed.append(name)
        except OSError:
            continue
    return removed
