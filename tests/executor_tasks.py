"""Task functions of tests/test_executors.py, in a module that imports nothing heavy (each
spawned worker imports it to unpickle them)."""

from __future__ import annotations

import os


def square_plus(x: int, y: int = 0) -> int:
    return x * x + y


def pid(_: int) -> int:
    return os.getpid()


def die_once(marker: str, x: int) -> int:
    """Kills its worker process the first time any task runs it (the marker records it)."""
    try:
        fd = os.open(marker, os.O_CREAT | os.O_EXCL | os.O_WRONLY)
    except FileExistsError:
        return x
    os.close(fd)
    os._exit(3)


def always_die(x: int) -> int:
    os._exit(3)


def fail(x: int) -> int:
    raise ZeroDivisionError(f"task {x}")
