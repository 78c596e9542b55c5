"""Child processes that die with their parent, whatever killed it.

A pool worker, the explorer's background computation or a local Dask worker is useless
once the process that started it is gone: nobody reads its results. Python's own
clean-up (``atexit``, ``ProcessPoolExecutor``'s shutdown, Dask's ``close``) runs only on an
orderly exit; after ``SIGKILL``, or ``SIGTERM`` with no handler, the children are
reparented and, idle, live forever. ``bind_to_parent`` runs in the child (a pool
``initializer``) and makes it exit when the parent dies, by two means:

* Linux: ``prctl(PR_SET_PDEATHSIG, SIGKILL)``. The kernel kills the child at once when its
  parent dies, even while the child holds the GIL in a long C call. The "parent" here is
  the *thread* that forked the child, so this is armed only when the caller says that
  thread lives as long as the child is needed (``pdeathsig=True``: the thread that runs
  the pool, not a short-lived callback thread).
* everywhere: a daemon thread polls ``os.getppid()`` every ``POLL_S`` seconds and calls
  ``os._exit`` when it no longer equals the parent's pid recorded by the parent itself
  (a reparented process has a new parent pid; a dead thread of a live parent does not
  change it, so this check never fires early).

The parent's pid is taken in the parent and passed in, so a parent that died before the
child got here is seen at once (the child's ``getppid()`` already differs).
multiprocessing's resource tracker needs nothing: it exits when the last process
holding its pipe (the parent and the workers) is gone (the tests check it).

A child is bound once it reaches ``bind_to_parent``, after its start-up (a spawned
interpreter imports numpy, numba and smap first: a second or two, longer on a loaded
machine). A child whose parent dies during that start-up exits as soon as it gets there.
"""

from __future__ import annotations

import ctypes
import ctypes.util
import os
import signal
import sys
import threading
import time

POLL_S = 0.5
"""Seconds between two checks of the parent pid."""
ORPHAN_EXIT_STATUS = 75
"""Exit status of a child that ends because its parent died."""
WATCH_THREAD_NAME = "smap-lifetime"
"""The watch thread's name, also at the OS level on Linux: a bound process shows it."""
_PR_SET_PDEATHSIG = 1
_PR_SET_NAME = 15

_BOUND: list[int] = []
"""The pids of the processes bound so far (forked children inherit the list)."""


def parent_token() -> int:
    """The pid to pass to ``bind_to_parent``; call it in the parent."""
    return os.getpid()


def _prctl(option: int, arg) -> bool:
    """Linux ``prctl(option, arg)``; False where unsupported."""
    if not sys.platform.startswith("linux"):
        return False
    try:
        libc = ctypes.CDLL(ctypes.util.find_library("c") or "libc.so.6", use_errno=True)
        return libc.prctl(option, arg, 0, 0, 0) == 0
    except (OSError, AttributeError):
        return False


def _set_pdeathsig() -> bool:
    """Ask the kernel for SIGKILL at the parent (thread)'s death; False where unsupported."""
    return _prctl(_PR_SET_PDEATHSIG, int(signal.SIGKILL))


def _watch(parent_pid: int, poll_s: float) -> None:
    _prctl(_PR_SET_NAME, ctypes.c_char_p(WATCH_THREAD_NAME.encode()))  # visible in ps -L, /proc/PID/task/*/comm
    while True:
        if os.getppid() != parent_pid:
            os._exit(ORPHAN_EXIT_STATUS)
        time.sleep(poll_s)


def bind_to_parent(parent_pid: int, *, pdeathsig: bool = True, poll_s: float = POLL_S) -> None:
    """Make this process exit when process ``parent_pid`` (its parent) dies.

    Call it in the child, early (a pool ``initializer``); ``parent_pid`` is
    ``parent_token()`` evaluated in the parent. Idempotent: a second call in the same
    process does nothing (a forked child, which inherits none of its parent's threads,
    binds itself anew).
    ``pdeathsig``: also arm Linux's parent-death signal (see the module docstring for when
    that is safe).
    """
    if os.getpid() in _BOUND:  # this process, not a parent it was forked from
        return
    _BOUND.append(os.getpid())
    if pdeathsig:
        _set_pdeathsig()
    if os.getppid() != parent_pid:  # the parent died before we got here
        os._exit(ORPHAN_EXIT_STATUS)
    threading.Thread(target=_watch, args=(parent_pid, poll_s), name=WATCH_THREAD_NAME, daemon=True).start()
