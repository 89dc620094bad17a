"""Futex waits on a word of shared memory (Linux): sleep in the kernel until another process changes it.

`wait(addr, expected, timeout_s)` returns when the 32-bit word at addr no longer holds `expected`,
when `wake(addr)` is called on it, or after timeout_s; `wake(addr)` wakes every waiter. The futexes
are shared (no FUTEX_PRIVATE_FLAG): the word lives in a mapping several processes share. Where the
syscall is not available (not Linux, an unknown machine) `wait` is a plain sleep of timeout_s, which
is correct for a caller that checks its condition again after each wait, only slower.
"""
from __future__ import annotations

import ctypes
import os
import time

FUTEX_WAIT, FUTEX_WAKE = 0, 1
INT_MAX = 2**31 - 1
_SYSCALL = {"x86_64": 202, "aarch64": 98, "riscv64": 98}.get(os.uname().machine)


class _Timespec(ctypes.Structure):
    _fields_ = [("tv_sec", ctypes.c_long), ("tv_nsec", ctypes.c_long)]


try:
    _libc = ctypes.CDLL(None, use_errno=True) if _SYSCALL is not None else None
    _syscall = _libc.syscall if _libc is not None else None
except (OSError, AttributeError):
    _syscall = None


def wait(addr: int, expected: int, timeout_s: float) -> None:
    if _syscall is None:
        time.sleep(timeout_s)
        return
    ts = _Timespec(int(timeout_s), int((timeout_s % 1.0) * 1e9))
    _syscall(_SYSCALL, ctypes.c_void_p(addr), FUTEX_WAIT, ctypes.c_int32(expected), ctypes.byref(ts), None, 0)


def wake(addr: int) -> None:
    if _syscall is not None:
        _syscall(_SYSCALL, ctypes.c_void_p(addr), FUTEX_WAKE, INT_MAX, None, None, 0)
