"""Processes as /proc shows them (Linux), for the tests that check that no worker, forkserver or compiler is
left behind: a process's descendants and whether a process is still alive (not a zombie)."""

from __future__ import annotations

from pathlib import Path


def descendants(pid: int) -> list[int]:
    """Every descendant process of ``pid`` (from /proc)."""
    parents: dict[int, list[int]] = {}
    for entry in Path("/proc").iterdir():
        if entry.name.isdigit():
            try:
                ppid = int((entry / "stat").read_text().rsplit(")", 1)[1].split()[1])
            except (OSError, IndexError, ValueError):
                continue
            parents.setdefault(ppid, []).append(int(entry.name))
    out, todo = [], [pid]
    while todo:
        for child in parents.get(todo.pop(), []):
            out.append(child)
            todo.append(child)
    return out


def alive(pid: int) -> bool:
    """Whether process ``pid`` exists and is not a zombie."""
    try:
        return Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()[0] != "Z"
    except (OSError, IndexError):
        return False


def fmu_loaded(pid: int) -> bool:
    """Whether process ``pid`` has an FMU's shared library mapped (a co-simulation is being built or runs: the
    command has installed its own signal handling by then)."""
    try:
        maps = Path(f"/proc/{pid}/maps").read_text()
    except OSError:
        return False
    return "/binaries/linux64/" in maps


def wait_until_fmu_loaded(proc, timeout: float = 120.0) -> None:  # noqa: ANN001 - a subprocess.Popen
    """Wait until the child ``proc`` has loaded an FMU (see :func:`fmu_loaded`); AssertionError if it exits or
    the timeout passes first. No fixed delay: a loaded machine only makes the wait longer."""
    import time

    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline and proc.poll() is None:
        if fmu_loaded(proc.pid):
            return
        time.sleep(0.02)
    raise AssertionError(f"the command never loaded an FMU (exit status {proc.poll()})")
