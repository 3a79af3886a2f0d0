"""The run report `frames/<shot>.report.json`: per frame where and how it was made, totals, versions.

Written atomically and updated as frames finish. Several runs may render into one folder at once
(different ranges), so each write is a read-merge-write under a lock: a run replaces the entries
of the frames it touched and keeps the others' (entries made from other settings are dropped).
"""

from __future__ import annotations

import json
import socket
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from ..io.images import write_json
from ..io.locks import file_lock
from ..io.simframes import ShotPaths

# Seconds between two writes while frames finish (the last write always happens).
WRITE_INTERVAL = 1.0
# Runs kept in the report's history.
MAX_RUNS = 20


def report_path(out: ShotPaths, shot_name: str) -> Path:
    return out.frames / f"{shot_name}.report.json"


@dataclass
class RunReport:
    """This run's part of one shot's report."""

    path: Path
    shot: str
    render_key: str
    simulation_key: str
    run: dict[str, Any]
    versions: dict[str, str]
    frames: dict[int, dict[str, Any]] = field(default_factory=dict)
    workers: dict[str, dict[str, Any]] = field(default_factory=dict)
    _written: float = 0.0

    def set(self, frame: int, entry: dict[str, Any], write: bool = True) -> None:
        self.frames[frame] = entry
        if write and time.monotonic() - self._written >= WRITE_INTERVAL:
            self.write()

    def write(self) -> None:
        self._written = time.monotonic()
        lock = self.path.with_name(f".{self.path.name}.lock")
        with file_lock(lock):
            old = _read(self.path)
            same = old.get("renderKey") == self.render_key and old.get("simulationKey") == self.simulation_key
            frames = dict(old.get("frames", {})) if same else {}
            for frame, entry in self.frames.items():
                name = f"{frame:04d}"
                if entry.get("status") == "skipped" and name in frames:
                    continue  # on disk from an earlier run: keep how that run made it
                frames[name] = entry
            runs = [r for r in (old.get("runs", []) if same else []) if r.get("id") != self.run["id"]]
            runs = (runs + [{**self.run, "updated": _now()}])[-MAX_RUNS:]
            workers = {**(old.get("workers", {}) if same else {}), **self.workers}
            write_json(self.path, {
                "shot": self.shot,
                "renderKey": self.render_key,
                "simulationKey": self.simulation_key,
                "frames": dict(sorted(frames.items())),
                "totals": totals(frames),
                "runs": runs,
                "workers": workers,
                "versions": self.versions,
            })


def totals(frames: dict[str, dict[str, Any]]) -> dict[str, Any]:
    by_status: dict[str, int] = {}
    for entry in frames.values():
        by_status[entry.get("status", "?")] = by_status.get(entry.get("status", "?"), 0) + 1
    seconds = [e["seconds"] for e in frames.values() if e.get("status") == "rendered" and "seconds" in e]
    return {
        "frames": len(frames),
        **{status: by_status.get(status, 0) for status in ("rendered", "skipped", "failed", "pending")},
        "failedFrames": sorted(int(f) for f, e in frames.items() if e.get("status") == "failed"),
        "renderSeconds": round(sum(seconds), 3),
        "meanSecondsPerFrame": round(sum(seconds) / len(seconds), 4) if seconds else None,
    }


def new_run(frames_text: str, runner: str) -> dict[str, Any]:
    import os

    return {
        "id": f"{socket.gethostname()}-{os.getpid()}-{time.time_ns()}",
        "host": socket.gethostname(),
        "pid": os.getpid(),
        "frames": frames_text,
        "runner": runner,
        "started": _now(),
    }


def _now() -> str:
    return time.strftime("%Y-%m-%dT%H:%M:%S%z")


def _read(path: Path) -> dict[str, Any]:
    try:
        data = json.loads(path.read_text(encoding="utf-8"))
    except (OSError, ValueError):
        return {}
    return data if isinstance(data, dict) else {}
