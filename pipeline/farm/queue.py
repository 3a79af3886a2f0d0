"""The frame queue: several shots' frames as tasks of `chunk` frames, run on a runner, handled as
render managers do (Deadline, Flamenco): a frame that raises is retried up to `retries` times and
then reported with its error while the others finish; a worker that failed `worker_failures`
different frames gets no more while another worker is healthy; frames on disk and current are
skipped, so a rerun renders only what is missing. Tasks are submitted a few per worker at a time,
so an exclusion applies to the rest of the queue.
"""

from __future__ import annotations

import dataclasses
from collections import deque
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from ..config import Shot
from ..io.simframes import ShotPaths
from ..render.loop import frame_keys, frames_to_render
from ..render.plan import render_plan
from .report import RunReport, new_run, report_path
from .worker import FrameTask, versions

# Tasks in flight per worker: one running, one waiting, so a worker never idles between tasks.
TASKS_PER_WORKER = 2


@dataclass(frozen=True)
class ShotJob:
    """One shot's part of the queue."""

    shot: Shot
    sim: ShotPaths
    out: ShotPaths
    frames: list[int]
    variant: str
    frames_text: str = ""
    """The --frames argument as given (for the report)."""


@dataclass
class JobResult:
    job: ShotJob
    rendered: list[int] = field(default_factory=list)
    skipped: list[int] = field(default_factory=list)
    stale: list[int] = field(default_factory=list)
    """Frames that were there but made from other settings (or a killed write): rendered again."""
    failed: dict[int, str] = field(default_factory=dict)
    """Frame -> its last error, after every retry."""
    seconds: list[float] = field(default_factory=list)
    cpu_seconds: list[float] = field(default_factory=list)
    """Per rendered frame: CPU seconds of the process that rendered it."""
    denoise_seconds: list[float] = field(default_factory=list)
    report: Path | None = None


@dataclass
class QueueResult:
    jobs: list[JobResult]
    excluded_workers: dict[str, list[str]]
    """Worker -> the frames it failed ('shot:frame'), for the workers given no more frames."""

    @property
    def failed(self) -> list[tuple[str, int, str]]:
        return [(r.job.shot.shot.name, f, e) for r in self.jobs for f, e in sorted(r.failed.items())]


def chunks(frames: Sequence[int], size: int) -> list[tuple[int, ...]]:
    return [tuple(frames[i : i + size]) for i in range(0, len(frames), size)]


def run_queue(
    jobs: Sequence[ShotJob],
    runner: Any,
    chunk: int = 1,
    retries: int = 2,
    overwrite: bool = False,
    worker_failures: int | None = 3,
    progress: Callable[[int, int], None] | None = None,
    on_record: Callable[[dict[str, Any]], None] | None = None,
) -> QueueResult:
    """Render every job's frames on `runner`; `on_record` sees each frame record as it arrives."""
    results = [JobResult(job) for job in jobs]
    reports: list[RunReport] = []
    pending: deque[tuple[int, FrameTask]] = deque()
    for index, (job, result) in enumerate(zip(jobs, results)):
        plan = render_plan(job.shot, job.sim)  # made (and saved) once, here: workers only read it
        keys = frame_keys(job.shot, job.sim, plan)
        name = job.shot.shot.name
        todo = frames_to_render(job.shot, job.out, job.frames, keys, overwrite, result)
        report = RunReport(
            report_path(job.out, name), name, keys.render, keys.simulation,
            new_run(job.frames_text, runner.name), versions(),
        )
        for f in result.skipped:
            report.set(f, {"status": "skipped"}, write=False)
        for f in todo:
            report.set(f, {"status": "pending"}, write=False)
        report.write()
        result.report = report.path
        reports.append(report)
        for frames in chunks(todo, chunk):
            task = FrameTask(
                job.shot, plan, str(job.sim.root.resolve()), str(job.out.root.resolve()), frames, job.variant,
                overwrite,
            )
            pending.append((index, task))

    total = sum(len(t.frames) for _, t in pending)
    done = 0
    if progress is not None:
        progress(0, total)
    failures: dict[str, set[str]] = {}
    excluded: set[str] = set()
    inflight: dict[Any, tuple[int, FrameTask]] = {}

    def healthy() -> list[str] | None:
        if not excluded:
            return None
        return [w for w in runner.workers() if w not in excluded] or None

    while pending or inflight:
        limit = TASKS_PER_WORKER * max(1, len(runner.workers()))
        while pending and len(inflight) < limit:
            index, task = pending.popleft()
            inflight[runner.submit(task, healthy())] = (index, task)
        for future in runner.wait_any(list(inflight)):
            index, task = inflight.pop(future)
            try:
                records = future.result()
            except Exception as exc:  # the whole task: a worker died once too often, unpicklable...
                worker = runner.worker_of_error(exc)
                error = (f"{type(exc).__name__}: {exc}".splitlines() or [type(exc).__name__])[0]
                records = [
                    {"frame": f, "status": "failed", "error": error, "worker": worker, "attempt": task.attempt,
                     "final": True}
                    for f in task.frames
                ]
            name = task.shot.shot.name
            for record in records:
                frame = record["frame"]
                if on_record is not None:
                    on_record(record)
                entry = {k: v for k, v in record.items() if k not in ("frame", "attempt", "final")}
                entry["attempts"] = record["attempt"]
                if record["status"] == "failed":
                    worker = record.get("worker")
                    if worker is not None and worker_failures is not None:
                        failures.setdefault(worker, set()).add(f"{name}:{frame}")
                        others = [w for w in runner.workers() if w != worker and w not in excluded]
                        if len(failures[worker]) >= worker_failures and others:
                            excluded.add(worker)
                    if task.attempt <= retries and not record.get("final"):
                        again = dataclasses.replace(task, frames=(frame,), attempt=task.attempt + 1)
                        pending.append((index, again))
                        reports[index].set(frame, {**entry, "status": "retrying"})
                        continue
                    results[index].failed[frame] = record.get("error", "failed")
                elif record["status"] == "rendered":
                    results[index].rendered.append(frame)
                    results[index].seconds.append(record["seconds"])
                    results[index].cpu_seconds.append(record.get("cpuSeconds", 0.0))
                    if "denoiseSeconds" in record:
                        results[index].denoise_seconds.append(record["denoiseSeconds"])
                else:
                    results[index].skipped.append(frame)
                reports[index].workers.setdefault(
                    str(record.get("worker")), {"host": record.get("host"), "pid": record.get("pid")}
                )
                reports[index].set(frame, entry)
                done += 1
                if progress is not None:
                    progress(done, total)
    for report in reports:
        report.run["finished"] = True
        report.run["excludedWorkers"] = sorted(excluded)
        report.write()
    for result in results:
        result.rendered.sort()
        result.skipped.sort()
    return QueueResult(results, {w: sorted(failures[w]) for w in sorted(excluded)})

