"""Fork hygiene: what every process that spawn, `--restart` and the test fork server fork does first.

The parent has imported and warmed up everything an agent needs (`warmup`), and forks children
that share those pages copy-on-write (`frozen`: the garbage collector's view frozen first, so the
children's collectors leave the pages shared). A child ignores Ctrl-C (a terminal's Ctrl-C goes to
the whole process group; the parent decides), closes every socket it inherited, asks the kernel
for a signal when its parent dies (PR_SET_PDEATHSIG), so none outlives it, and gives up if the
parent died before that request took.
"""
from __future__ import annotations

import contextlib
import gc
import os
import signal
import stat
import sys
import time

STOP_GRACE_S = 5.0      # wall s a child has to stop on SIGTERM before SIGKILL


def set_pdeathsig(sig: int = signal.SIGTERM) -> None:
    try:
        import ctypes
        libc = ctypes.CDLL(None, use_errno=True)
        libc.prctl(1, sig, 0, 0, 0)     # PR_SET_PDEATHSIG
    except Exception:       # noqa: BLE001 - not Linux: the parent's stop is then the only stop
        pass


def close_inherited_sockets() -> None:
    """Close every socket fd the child inherited. The parent holds no Python socket objects when it
    forks, so these are fds it was handed from outside or that a native library owns (e.g. a zenoh
    session the parent opens): a child must not keep them open or use them."""
    try:
        fds = os.listdir("/proc/self/fd")
    except OSError:
        return
    for name in fds:
        fd = int(name)
        if fd <= 2:
            continue
        try:
            if stat.S_ISSOCK(os.fstat(fd).st_mode):
                os.close(fd)
        except OSError:
            pass


def child_setup(parent_pid: int, death_signal: int = signal.SIGTERM, own_session: bool = False) -> None:
    """The first thing a forked child does; exits at once if its parent is already gone.
    own_session: a session (and so a scheduler autogroup) of its own: busy agents cannot starve it."""
    signal.signal(signal.SIGINT, signal.SIG_IGN)
    signal.signal(signal.SIGTERM, signal.SIG_DFL)
    if own_session:
        os.setsid()
    close_inherited_sockets()
    set_pdeathsig(death_signal)
    if os.getppid() != parent_pid:            # the parent died between fork and prctl
        os._exit(1)


def fork_child(body, own_session: bool = False) -> int:
    """Fork a child that runs body() after `child_setup` and exits with its code (1 if it raises:
    the error is printed, never unwound into the parent's code); returns its pid."""
    sys.stdout.flush()
    sys.stderr.flush()
    parent = os.getpid()
    pid = os.fork()
    if pid:
        return pid
    code = 1
    try:
        child_setup(parent, own_session=own_session)
        code = body()
    except BaseException as e:  # noqa: BLE001 - report, never unwind into the parent's code
        print(f"quadswarm: {type(e).__name__}: {e}", file=sys.stderr)
    finally:
        try:
            sys.stdout.flush()
            sys.stderr.flush()
        finally:
            os._exit(code)


@contextlib.contextmanager
def frozen():
    """Fork in here: the warmed-up objects are frozen, so the children's garbage collectors leave their
    pages shared."""
    sys.stdout.flush()
    sys.stderr.flush()
    gc.collect()
    gc.freeze()
    try:
        yield
    finally:
        gc.unfreeze()


def describe(status: int) -> str:
    """How a child ended, from its wait status: 'killed by SIGKILL', 'exit code 1'."""
    if os.WIFSIGNALED(status):
        sig = os.WTERMSIG(status)
        try:
            name = signal.Signals(sig).name
        except ValueError:
            name = str(sig)
        return f"killed by {name}"
    return f"exit code {os.waitstatus_to_exitcode(status)}"


def stop_all(pids, grace_s: float = STOP_GRACE_S) -> None:
    """SIGTERM every child in pids, SIGKILL those still there after grace_s; reaps them all."""
    live = set(pids)
    for pid in live:
        with contextlib.suppress(ProcessLookupError):
            os.kill(pid, signal.SIGTERM)
    deadline = time.monotonic() + grace_s
    while live and time.monotonic() < deadline:
        try:
            pid, _ = os.waitpid(-1, os.WNOHANG)
        except ChildProcessError:
            return
        if pid == 0:
            time.sleep(0.05)
        else:
            live.discard(pid)
    for pid in live:
        with contextlib.suppress(ProcessLookupError, ChildProcessError):
            os.kill(pid, signal.SIGKILL)
            os.waitpid(pid, 0)
