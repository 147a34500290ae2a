"""An advisory lock file so that two annotators never silently overwrite one labels file.

``LABELS.h5.lock`` is created exclusively (``O_CREAT | O_EXCL``) and holds, as
JSON, who holds it: process id, host name, user, start time and command line.
A lock left by a process that no longer runs on this host is stale and taken
over with a warning; a lock held by a live process, or by any process on
another host (whose liveness cannot be checked from here), is refused with a
message that says who holds it and how to break it (``--force-unlock``).

A labels file has one lock whatever name reaches it: the lock is named after the
file's resolved path (a symbolic link locks its target), and it records the
file's device and inode, so that a lock beside another name of the same file (a
hard link in the same folder) refuses too. Hard links in other folders are not
found (no lock is looked for there); each save writes a new file, which splits
such links, and the annotator warns when the file has several.
"""

from __future__ import annotations

import getpass
import json
import logging
import os
import socket
import time
from pathlib import Path
from typing import Any

from magsuture.errors import InputError
from magsuture.formats.common import command_line

__all__ = ["LockHeldError", "LabelsLock", "lock_path_for", "pid_alive"]

log = logging.getLogger(__name__)


class LockHeldError(InputError):
    """The labels file is locked by another annotator."""


def lock_path_for(labels_path: os.PathLike | str) -> Path:
    """The lock file that guards ``labels_path``: its resolved path (links followed) plus ``.lock``."""
    p = Path(os.path.realpath(labels_path))
    return p.with_name(p.name + ".lock")


def _inode(path: Path) -> list[int] | None:
    """``[device, inode]`` of an existing file, None when it does not exist (yet)."""
    try:
        st = path.stat()
    except OSError:
        return None
    return [int(st.st_dev), int(st.st_ino)]


def pid_alive(pid: int) -> bool:
    """Whether a process with this id runs on this host (a zombie counts as gone)."""
    if pid <= 0:
        return False
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    except PermissionError:
        return True
    stat = Path(f"/proc/{pid}/stat")
    try:
        # A zombie has exited and will never write again.
        return stat.read_text().rsplit(")", 1)[1].split()[0] != "Z"
    except (OSError, IndexError):
        return True


def _user() -> str:
    try:
        return getpass.getuser()
    except Exception:  # noqa: BLE001 - no user name is not an error
        return "?"


class LabelsLock:
    """Exclusive ownership of a labels file for one annotating process.

    Parameters
    ----------
    labels_path : path-like
        The labels file to guard; the lock lives beside it.
    force : bool
        Break an existing lock whoever holds it (the ``--force-unlock`` option),
        for a lock whose owner is known to be gone.
    """

    def __init__(self, labels_path: os.PathLike | str, *, force: bool = False) -> None:
        self.labels_path = Path(os.path.realpath(labels_path))
        self.path = lock_path_for(labels_path)
        self.force = force
        self.acquired = False
        self._token = ""

    def describe_holder(self, info: dict[str, Any]) -> str:
        started = info.get("started")
        when = time.strftime("%Y-%m-%d %H:%M:%S", time.localtime(started)) if isinstance(started, (int, float)) else "?"
        return f"process {info.get('pid', '?')} of user {info.get('user', '?')} on host {info.get('host', '?')} since {when}"

    def read(self) -> dict[str, Any] | None:
        """The holder recorded in the lock file, None when there is none (or it is unreadable)."""
        try:
            return json.loads(self.path.read_text(encoding="utf-8"))
        except FileNotFoundError:
            return None
        except (OSError, ValueError):
            return {}

    def acquire(self) -> "LabelsLock":
        """Take the lock or raise :class:`LockHeldError` naming its holder."""
        self.path.parent.mkdir(parents=True, exist_ok=True)
        for _ in range(3):
            try:
                fd = os.open(self.path, os.O_WRONLY | os.O_CREAT | os.O_EXCL, 0o644)
            except FileExistsError:
                self._handle_existing()
                continue
            self._token = f"{os.getpid()}-{time.time_ns()}"
            inode = _inode(self.labels_path)
            info = {
                "pid": os.getpid(),
                "host": socket.gethostname(),
                "user": _user(),
                "started": time.time(),
                "command": command_line(),
                "token": self._token,
                "labels": str(self.labels_path),
                "inode": inode,
            }
            with os.fdopen(fd, "w", encoding="utf-8") as f:
                json.dump(info, f)
            self.acquired = True
            if inode is not None:
                try:
                    self._check_other_names(inode)
                except BaseException:
                    self.release()
                    raise
            return self
        raise LockHeldError(f"{self.path}: could not take the lock (another annotator keeps re-creating it)")

    def _stale(self, info: dict[str, Any]) -> bool:
        """Whether a lock's holder is known to be gone: a process of this host that no longer runs."""
        pid = info.get("pid")
        return bool(info) and info.get("host") == socket.gethostname() and isinstance(pid, int) and not pid_alive(pid)

    def _handle_existing(self) -> None:
        info = self.read()
        if info is None:
            return  # removed meanwhile: try again
        holder = self.describe_holder(info) if info else "an unknown process (the lock file is unreadable)"
        if self.force:
            log.warning("%s: breaking the lock held by %s (--force-unlock)", self.path, holder)
        elif self._stale(info):
            log.warning("%s: taking over a stale lock of %s, which no longer runs", self.path, holder)
        else:
            raise LockHeldError(
                f"{self.labels_path}: is being edited by {holder} (lock file {self.path}); "
                "close that annotator first, or, if it is gone (a crashed session, another machine), "
                "re-run with --force-unlock"
            )
        try:
            self.path.unlink()
        except FileNotFoundError:
            pass

    def _check_other_names(self, inode: list[int]) -> None:
        """Refuse when a lock beside another name of the same file (a hard link) is held.

        Only the labels file's own folder is searched: a lock lives beside the
        name it guards. A lock whose holder is gone is ignored; ``force`` breaks
        a live one, as for this name's own lock.
        """
        for other in sorted(self.path.parent.glob("*.lock")):
            if other == self.path:
                continue
            try:
                info = json.loads(other.read_text(encoding="utf-8"))
            except (OSError, ValueError):
                continue  # not a lock of ours, or unreadable: it names no inode
            if not isinstance(info, dict) or info.get("inode") != inode or self._stale(info):
                continue
            holder = self.describe_holder(info)
            if not self.force:
                raise LockHeldError(
                    f"{self.labels_path}: is the same file as {info.get('labels', other)} (a hard link), which is being "
                    f"edited by {holder} (lock file {other}); close that annotator first, or, if it is gone, "
                    "re-run with --force-unlock"
                )
            log.warning("%s: breaking the lock of the same file held by %s (--force-unlock)", other, holder)
            try:
                other.unlink()
            except FileNotFoundError:
                pass
        try:
            links = self.labels_path.stat().st_nlink
        except OSError:
            return
        if links > 1:
            log.warning("%s: has %d hard links; each save writes a new file under this name, so the other names "
                        "keep the labels as they are now", self.labels_path, links)

    def owned(self) -> bool:
        """Whether the lock file on disk is still this object's (nobody broke it)."""
        if not self.acquired:
            return False
        info = self.read()
        return bool(info) and info.get("token") == self._token

    def release(self) -> None:
        """Remove the lock file if it is still ours."""
        if self.acquired and self.owned():
            try:
                self.path.unlink()
            except FileNotFoundError:
                pass
        self.acquired = False

    def __enter__(self) -> "LabelsLock":
        return self.acquire()

    def __exit__(self, *exc: object) -> None:
        self.release()
