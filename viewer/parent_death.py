"""Children die with the server: job workers, the int8 gate's worker and what they started.

A server killed with `kill -9` runs no cleanup, so its children must notice on their own: before,
a training worker trained on and saved a checkpoint while the restarted server listed its job as
failed, and the int8 gate's worker (~240 MB) with its multiprocessing resource tracker lived 20
minutes on. Each child calls `die_with_parent(server_pid)` first thing:

- Linux's parent-death signal (`prctl(PR_SET_PDEATHSIG)` through ctypes): the kernel signals
  the child the moment its parent goes. It is tied to the parent's *thread* that started the
  child, so it is set only where that thread lives as long as the server (`pdeathsig=True`: the
  job queue's monitor thread starts every job worker).
- A watchdog thread polls the parent's pid (`os.getppid()` changes when the parent dies): the
  cover everywhere else, and on systems without prctl.

A job worker leads its own process group (`start_new_session`), so it ends the whole group (an
experiment's trial processes, DataLoader workers); the gate's worker shares the server's group
and ends only itself. The resource tracker then sees its last user's pipe close and exits.
"""

from __future__ import annotations

import ctypes
import os
import signal
import sys
import threading
import time
from types import FrameType

PR_SET_PDEATHSIG = 1  # linux/prctl.h
WATCH_EVERY_S = 0.5  # how often the watchdog looks at the parent


def _end(group: bool) -> None:
    """End this process, and with `group` every process of its group, at once."""
    if group:
        try:
            os.killpg(os.getpgrp(), signal.SIGKILL)  # this process is in it: never returns
        except OSError:
            pass
    os.kill(os.getpid(), signal.SIGKILL)


def _set_pdeathsig(sig: int) -> bool:
    if not sys.platform.startswith("linux"):
        return False
    try:
        libc = ctypes.CDLL(None, use_errno=True)
        return libc.prctl(PR_SET_PDEATHSIG, sig, 0, 0, 0) == 0
    except (OSError, AttributeError):
        return False


def die_with_parent(parent_pid: int, *, group: bool = False, pdeathsig: bool = False) -> None:
    """End this process (and its group with `group`) when the process `parent_pid` is gone.

    `group` is only for a process that leads its own group (`start_new_session`): ending the
    group of a process that shares its parent's would end the parent's siblings too.
    """
    if group and os.getpgrp() != os.getpid():
        raise ValueError("group=True needs a process that leads its own process group")
    if pdeathsig:
        if group:  # the group ends from a handler; the signal itself would end only this one
            def on_parent_death(signum: int, frame: FrameType | None) -> None:
                _end(group=True)

            signal.signal(signal.SIGUSR2, on_parent_death)
        _set_pdeathsig(signal.SIGUSR2 if group else signal.SIGKILL)
    if os.getppid() != parent_pid:  # the parent went before the signal was set
        _end(group)

    def watch() -> None:
        while os.getppid() == parent_pid:
            time.sleep(WATCH_EVERY_S)
        _end(group)

    threading.Thread(target=watch, name="parent-watch", daemon=True).start()


__all__ = ["die_with_parent"]
