"""A vehicle's processes (autopilot + simulator, as the launchers start them): stopping them
cleanly, and saying which of them died."""
from __future__ import annotations

import signal
import subprocess


def stop_processes(procs: list[subprocess.Popen], timeout_s: float = 10.0,
                   sig: int = signal.SIGINT) -> list[int]:
    """``sig`` (SIGINT or SIGTERM: both are the processes' clean stop; SIGTERM also ends one
    still starting up without a traceback) to every process still running, then their exit
    codes; one that has not stopped after ``timeout_s`` is killed."""
    for p in procs:
        if p.poll() is None:
            p.send_signal(sig)
    codes = []
    for p in procs:
        try:
            p.wait(timeout_s)
        except subprocess.TimeoutExpired:
            p.kill()
            p.wait()
        codes.append(p.returncode)
    return codes


def process_died(procs, logs) -> str | None:
    for name, p in zip(("autopilot", "simulator"), procs):
        if p.poll() is not None:
            where = f" (see {logs[name]})" if logs.get(name) else ""
            return f"the {name} exited with code {p.returncode}{where}"
    return None
