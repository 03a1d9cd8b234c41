"""Files inside a run directory, opened so that the directory cannot be turned against its user.

A run directory may come from anywhere (a colleague's tarball, a shared scratch disk), so
nothing in it is trusted to point where its name says: every file the tools open there is
opened with ``O_NOFOLLOW`` (a symlink is refused, naming it), must be a regular file (not a
FIFO, a device or a directory), and is read with a size bound. Writes go to a fresh
temporary file (``O_EXCL``, never an existing path) that is renamed into place; a rename
replaces a symlink itself, never its target. Nothing here writes, truncates, renames or
removes anything outside the directory it is given.

A directory in use can be held open (:func:`open_dir`) and written relative to its
descriptor (``write_atomic(..., dir_fd=)``), so a swap of its name for a link cannot send a
write elsewhere; :func:`replaced` says whether its path still leads to the directory held.
A whole tree (a run's ``checkpoints/``) is checked with :func:`check_tree`: a bounded walk
by ``lstat`` only (a FIFO is never opened) that refuses any link, FIFO, socket or device.
"""

from __future__ import annotations

import errno
import io
import os
import re
import stat
import sys
import zipfile
import zlib

import numpy as np

from pi2jax.errors import UnsafePath

__all__ = [
    "UnsafePath",
    "check_entry",
    "check_tree",
    "open_dir",
    "replaced",
    "held_path",
    "whereabouts",
    "open_file",
    "read_bytes",
    "write_atomic",
    "write_atomic_all",
    "check_outputs",
    "failure",
    "ensure_dir",
    "remove_stale_temporaries",
    "read_npz",
]

TMP_SUFFIX = re.compile(r"^(?P<name>.+)\.tmp-(?P<pid>\d+)$")
# entries :func:`check_tree` walks at most: a step holds about 20 (more with a large state), so
# this is thousands of kept steps (run.keep_checkpoints); walking them all takes well under a second
TREE_MAX_ENTRIES = 200_000
TREE_MAX_DEPTH = 16  # directories it descends at most (orbax's deepest files are 4 below a step)
PROC_FD = "/proc/self/fd" if sys.platform.startswith("linux") and os.path.isdir("/proc/self/fd") else None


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


def open_dir(path: str | os.PathLike, dir_fd: int | None = None, label: str | None = None,
             follow: bool = False) -> int:
    """Open a directory to hold it, without following a symlink in the last component.

    Args:
        path: the directory (relative to ``dir_fd`` when given).
        dir_fd: a directory descriptor ``path`` is relative to, or None.
        label: the path in messages (default ``path``).
        follow: follow a symlink in the last component too (a path the user named, such
            as a run directory given as ``runs/latest``).

    Returns:
        The descriptor (``O_RDONLY | O_DIRECTORY``, close-on-exec).

    Raises:
        UnsafePath: ``path`` is a symlink or not a directory (never opened: a FIFO cannot hang).
        OSError: as ``os.open`` (missing, no permission, ...).
    """
    path = os.fspath(path)
    flags = os.O_RDONLY | os.O_DIRECTORY | os.O_CLOEXEC | getattr(os, "O_NONBLOCK", 0) | (0 if follow else os.O_NOFOLLOW)
    try:
        return os.open(path, flags, dir_fd=dir_fd)
    except OSError as e:
        if e.errno not in (errno.ELOOP, errno.ENOTDIR):
            raise
        try:
            what = _describe(os.stat(path, dir_fd=dir_fd, follow_symlinks=False).st_mode)
        except OSError:
            what = "a symbolic link" if e.errno == errno.ELOOP else "not a directory"
        raise UnsafePath(e.errno, f"{label or path} is {what}, not a directory; refusing to use it") from None


def replaced(fd: int, path: str | os.PathLike) -> str | None:
    """Whether ``path`` no longer leads to the directory held open as ``fd``.

    Every component of ``path`` is resolved, so a parent directory swapped for a link is
    found as well as the last component; a link that still leads to the directory held
    is no replacement (whatever is written through it lands there).

    Returns:
        None if ``path`` leads to that very directory, else what it is now ("a symbolic
        link", "another directory", "missing", ...).
    """
    try:
        if os.path.samestat(os.stat(path), os.fstat(fd)):
            return None
    except FileNotFoundError:
        pass
    except OSError as e:
        return f"unreadable: {e.strerror}"
    try:
        mode = os.lstat(path).st_mode
    except FileNotFoundError:
        return "missing"
    except OSError as e:
        return f"unreadable: {e.strerror}"
    if stat.S_ISREG(mode):
        return "a file"
    return "another directory" if stat.S_ISDIR(mode) else _describe(mode)


def held_path(fd: int) -> str | None:
    """Where the directory held as ``fd`` is now (it may have been renamed), or None where
    that cannot be told (no ``/proc``) or it was removed."""
    if PROC_FD is None:
        return None
    try:
        where = os.readlink(f"{PROC_FD}/{fd}")
    except OSError:
        return None
    return None if where.endswith(" (deleted)") or not where.startswith("/") else where


def whereabouts(fd: int, what: str) -> str:
    """The end of a message saying where ``what`` (e.g. "the checkpoints saved") is, in
    the directory held as ``fd``: there ``, now PATH``, there under a name that cannot be
    told, or removed with it."""
    try:
        if os.fstat(fd).st_nlink == 0:
            return f"{what} were in the directory held, which was removed"
    except OSError:
        pass
    where = held_path(fd)
    return f"{what} are in the directory held, " + (f"now {where}" if where else "renamed (its new name cannot be told here)")


def check_tree(fd: int, label: str, max_entries: int | None = None, max_depth: int | None = None) -> int:
    """Refuse a directory tree holding anything but regular files and real directories.

    The walk goes by ``lstat`` relative to each directory's descriptor (``fstatat``): a
    link is never followed, a FIFO, socket or device never opened, and a directory is
    opened with ``O_NOFOLLOW | O_DIRECTORY`` only after ``lstat`` said it is one. It is
    bounded in entries and depth, so a huge or deep tree is refused quickly.

    Args:
        fd: the tree's top directory, held open (not closed here).
        label: its path, in messages.
        max_entries, max_depth: the bounds (default :data:`TREE_MAX_ENTRIES`,
            :data:`TREE_MAX_DEPTH`).

    Returns:
        The number of entries walked.

    Raises:
        UnsafePath: naming the first entry that is not a regular file or a directory, or
            the bound passed.
    """
    max_entries = TREE_MAX_ENTRIES if max_entries is None else max_entries
    max_depth = TREE_MAX_DEPTH if max_depth is None else max_depth
    count = 0

    def walk(dfd: int, rel: str, depth: int) -> None:
        nonlocal count
        with os.scandir(dfd) as it:
            names = sorted(e.name for e in it)
        for name in names:
            count += 1
            where = f"{label}/{rel}{name}"
            if count > max_entries:
                raise UnsafePath(errno.E2BIG, f"{label} holds more than {max_entries} entries; refusing to walk it")
            try:
                mode = os.stat(name, dir_fd=dfd, follow_symlinks=False).st_mode
            except FileNotFoundError:  # removed meanwhile
                continue
            if stat.S_ISREG(mode):
                continue
            if not stat.S_ISDIR(mode):
                raise UnsafePath(errno.EINVAL, f"{where} is {_describe(mode)}; refusing to use it")
            if depth >= max_depth:
                raise UnsafePath(errno.ELOOP, f"{where} is nested more than {max_depth} directories deep "
                                              f"in {label}; refusing to walk it")
            child = open_dir(name, dir_fd=dfd, label=where)
            try:
                walk(child, f"{rel}{name}/", depth + 1)
            finally:
                os.close(child)

    walk(fd, "", 0)
    return count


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


def _fresh_temporary(path: str, dir_fd: int | None = None) -> tuple[str, int]:
    tmp = f"{path}.tmp-{os.getpid()}"
    try:
        os.unlink(tmp, dir_fd=dir_fd)  # a leftover of this PID (or a planted link): unlink never follows
    except FileNotFoundError:
        pass
    except IsADirectoryError:
        raise UnsafePath(errno.EISDIR, f"{tmp} is a directory; remove it to write {path}") from None
    flags = os.O_WRONLY | os.O_CREAT | os.O_EXCL | os.O_NOFOLLOW | os.O_CLOEXEC
    return tmp, os.open(tmp, flags, 0o644, dir_fd=dir_fd)


def write_atomic(path: str | os.PathLike, data: str | bytes, dir_fd: int | None = None) -> None:
    """Write a file so that it is either the old or the complete new one, even after a kill.

    The data go to a new ``<path>.tmp-<pid>`` (created exclusively, so no existing file or
    link is written through), are synced, and renamed over ``path``.

    Args:
        path: the file; with ``dir_fd``, relative to that directory (held open, so the
            write lands in it whatever happens to its name meanwhile).

    Raises:
        UnsafePath: ``path`` is a directory (or its temporary name is one).
        OSError: the write failed (no space, read-only, file-size limit, ...).
    """
    path = os.fspath(path)
    try:
        is_dir = stat.S_ISDIR(os.stat(path, dir_fd=dir_fd, follow_symlinks=False).st_mode)
    except FileNotFoundError:
        is_dir = False
    if is_dir:
        raise UnsafePath(errno.EISDIR, f"{path} is a directory, not a regular file; refusing to replace it")
    tmp, fd = _fresh_temporary(path, dir_fd)
    try:
        with os.fdopen(fd, "wb") as f:
            f.write(data.encode() if isinstance(data, str) else data)
            f.flush()
            os.fsync(f.fileno())
        os.replace(tmp, path, src_dir_fd=dir_fd, dst_dir_fd=dir_fd)
    except BaseException:
        try:
            os.unlink(tmp, dir_fd=dir_fd)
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


_NPY_HEADER_LIMIT = 1 << 16  # bytes of an .npy header (numpy writes under 200)


def read_npz(path: str | os.PathLike, arrays: dict[str, tuple[str, int]], max_elements: int,
             limit: int) -> dict[str, np.ndarray]:
    """Named arrays of an ``.npz`` file, read without trusting it: never through a link, at
    most ``limit`` bytes on disk, every member's uncompressed size and ``.npy`` header
    (dtype, rank, shape) checked before anything is allocated, no pickle, floats finite.

    Args:
        path: the file.
        arrays: ``{name: (kinds, ndim)}`` of the arrays wanted: ``kinds`` the dtype kinds
            accepted (``"f"``, ``"iu"``), ``ndim`` the rank. A name missing from the file is
            missing from the result; other members are not read.
        max_elements: the most elements any one array may hold.
        limit: the most bytes the file may hold.

    Raises:
        UnsafePath: a link or not a regular file.
        OSError: larger than ``limit``, or unreadable.
        ValueError: not an npz file, or a member that is not what it must be (one line,
            naming the member).
    """
    data = read_bytes(path, limit)
    try:
        zf = zipfile.ZipFile(io.BytesIO(data))
    except (zipfile.BadZipFile, EOFError, ValueError) as e:
        raise ValueError(f"not an npz file ({' '.join(str(e).split())[:120]})") from None
    out = {}
    with zf:
        members = {info.filename: info for info in zf.infolist()}
        for name, (kinds, ndim) in arrays.items():
            info = members.get(f"{name}.npy")
            if info is None:
                continue
            out[name] = _read_npy(zf, info, name, kinds, ndim, max_elements)
    return out


def _read_npy(zf: zipfile.ZipFile, info: zipfile.ZipInfo, name: str, kinds: str, ndim: int,
              max_elements: int) -> np.ndarray:
    most = max_elements * 16 + _NPY_HEADER_LIMIT
    if info.file_size > most:
        raise ValueError(f"{name} unpacks to {info.file_size} bytes, more than the {most} it can hold")
    try:
        with zf.open(info) as f:
            version = np.lib.format.read_magic(f)
            if version == (1, 0):
                shape, fortran, dtype = np.lib.format.read_array_header_1_0(f, max_header_size=_NPY_HEADER_LIMIT)
            elif version in ((2, 0), (3, 0)):
                shape, fortran, dtype = np.lib.format.read_array_header_2_0(f, max_header_size=_NPY_HEADER_LIMIT)
            else:
                raise ValueError(f"npy format version {version} is not supported")
            if dtype.hasobject or dtype.kind not in kinds:
                raise ValueError(f"its dtype is {dtype}, not {'/'.join(_KIND_NAMES.get(k, k) for k in kinds)}")
            if len(shape) != ndim:
                raise ValueError(f"it has shape {list(shape)}, not {ndim} axes")
            n = 1
            for d in shape:
                n *= int(d)
            if n > max_elements:
                raise ValueError(f"its header claims shape {list(shape)} ({n} values), more than the {max_elements} "
                                 "it can hold")
            nbytes = n * dtype.itemsize
            raw = f.read(nbytes + 1)
    except (zipfile.BadZipFile, EOFError, OSError, zlib.error) as e:
        raise ValueError(f"{name} is damaged ({type(e).__name__}: {' '.join(str(e).split())[:120]})") from None
    except ValueError as e:
        raise ValueError(f"{name}: {' '.join(str(e).split())[:200]}") from None
    if len(raw) != nbytes:
        raise ValueError(f"{name} holds {len(raw)} bytes of data, its header says {nbytes}")
    a = np.frombuffer(raw, dtype=dtype).reshape(shape, order="F" if fortran else "C").copy()
    if dtype.kind == "f" and not np.all(np.isfinite(a)):
        raise ValueError(f"{name} holds {int(np.sum(~np.isfinite(a)))} non-finite values (NaN or infinite)")
    return a


_KIND_NAMES = {"f": "floating point", "i": "integer", "u": "unsigned integer"}
