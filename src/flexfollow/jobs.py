"""The independent output jobs of one run (figures, logs) on up to three processes.

Drawing a run's figures takes about as long as writing its CSV and MCAP log
(docs/outputs.md), and neither needs the other, so after the simulation the
command splits them between itself and one forked helper process: about
halves the wall time of the output stage on a machine with two or more cores.
:func:`run_jobs` forks the helper once the result exists (it inherits it
through ``fork``: nothing is copied or pickled); :class:`Helper` forks it
*before* the simulation, so that it imports the plotting library (half a
second) on idle time of the second core while the simulation runs (at the
SCHED_IDLE policy where it may come back from it, so it does not slow the
simulation), and then receives the
result pickled (a few ms for a 10-minute run), and forks itself, warm, to
share its jobs (:func:`_share_with_fork`: the figures outweigh the logs, so
three processes finish sooner on two cores). Either reports each failure
back, named; where ``fork`` is not available (not Linux), with one core, or
inside a daemonic process, the jobs run one after the other in this process,
with the same outputs.
"""

from __future__ import annotations

import contextlib
import ctypes
import importlib
import multiprocessing
import os
import signal
import sys
import traceback
from collections.abc import Callable, Iterator, Sequence
from dataclasses import dataclass
from multiprocessing.connection import Connection
from multiprocessing.reduction import ForkingPickler

__all__ = ["Helper", "Job", "can_fork", "die_with_parent", "run_jobs"]


@dataclass(frozen=True)
class Job:
    """One output: what it writes (for messages), its cost estimate [s], the action."""

    label: str
    cost: float
    action: Callable[[], object]


def can_fork() -> bool:
    """Whether a helper process can take half of the jobs (module docstring)."""
    if not sys.platform.startswith("linux"):
        return False
    if multiprocessing.current_process().daemon:
        return False
    return _cores() >= 2


_PR_SET_PDEATHSIG = 1
"""prctl(2) option: the signal this process gets when its parent ends (Linux)."""


def die_with_parent(parent: int) -> None:
    """In a forked helper: end when the parent (its pid, read before the fork)
    ends, however it ends (SIGKILL included), instead of running on as an
    orphan. Linux only (prctl); a no-op elsewhere, where no helper is forked
    (:func:`can_fork`). Without prctl the helpers still end at the parent's
    end of their pipe."""
    if not sys.platform.startswith("linux"):
        return
    try:
        libc = ctypes.CDLL(None, use_errno=True)
        armed = libc.prctl(_PR_SET_PDEATHSIG, signal.SIGKILL, 0, 0, 0) == 0
    except (OSError, AttributeError):  # pragma: no cover - no libc prctl
        armed = False
    if armed and os.getppid() != parent:  # the parent ended before the signal was armed
        os._exit(1)


def split(jobs: Sequence[Job]) -> tuple[list[Job], list[Job]]:
    """(this process's jobs, the helper's): longest first into the lighter share."""
    mine: list[Job] = []
    theirs: list[Job] = []
    load = [0.0, 0.0]
    for job in sorted(jobs, key=lambda j: -j.cost):
        if load[0] <= load[1]:
            mine.append(job)
            load[0] += job.cost
        else:
            theirs.append(job)
            load[1] += job.cost
    return mine, theirs


def _helper(jobs: Sequence[Job], out: Connection, parent: int) -> None:
    die_with_parent(parent)
    for job in jobs:
        try:
            job.action()
        except BaseException:  # every failure goes back to the parent, named
            out.send((job.label, traceback.format_exc()))
            out.close()
            os._exit(1)
    out.send(None)
    out.close()


def _share_with_fork(jobs: Sequence[Job]) -> tuple[str, str] | None:
    """In the early helper: run ``jobs``, split (:func:`split`) between itself and a
    process forked from it now, warm (it inherits the imported plotting library);
    returns the first failure as (label, traceback), None when every job succeeded.

    The parent's outputs (the logs) and the helper's (the figures) are unequal:
    the figures of a run cost about twice its logs, so the figures alone would be
    the output stage's critical path. Three processes on two cores finish it
    sooner; with one job, or one core, the jobs run here one after the other."""
    if len(jobs) < 2 or _cores() < 2:
        return _run_here(jobs)
    mine, theirs = split(jobs)
    ctx = multiprocessing.get_context("fork")
    receive, send = ctx.Pipe(duplex=False)
    me = os.getpid()
    pid = os.fork()
    if pid == 0:  # pragma: no cover - the child's coverage is not collected
        # The child runs its jobs and ends here, whatever happens: it must never
        # unwind into the helper's loop (which would answer the parent a second time).
        code = 1
        try:
            receive.close()
            _helper(theirs, send, me)  # reports; on a job's failure it ends the process
            code = 0
        finally:
            os._exit(code)
    send.close()
    report: tuple[str, str] | None = None
    try:
        report = _run_here(mine)
    finally:  # the fork is always heard and reaped, even when this side is interrupted
        try:
            theirs_report = receive.recv()
        except EOFError:
            theirs_report = None
        receive.close()
        _, status = os.waitpid(pid, 0)
    if theirs_report is None and os.waitstatus_to_exitcode(status) != 0:
        labels = ", ".join(j.label for j in theirs)
        theirs_report = (
            labels,
            f"the helper's fork writing them ended without a report "
            f"(exit {os.waitstatus_to_exitcode(status)})",
        )
    return report if report is not None else theirs_report


def _run_here(jobs: Sequence[Job]) -> tuple[str, str] | None:
    """Run ``jobs`` in this process in order; the first failure as (label, traceback)."""
    for job in jobs:
        try:
            job.action()
        except BaseException:  # SystemExit from a job too: reported, named
            return job.label, traceback.format_exc()
    return None


def _cores() -> int:
    try:
        return len(os.sched_getaffinity(0))
    except AttributeError:  # pragma: no cover - Linux always has it
        return os.cpu_count() or 1


def run_jobs(jobs: Sequence[Job], *, parallel: bool | None = None) -> None:
    """Run every job; in two processes when :func:`can_fork` (or ``parallel``) says so.

    Raises:
        RuntimeError: a job in the helper process failed (its label and traceback),
            or the helper died without a report.
        Exception: whatever a job in this process raised (after the helper has ended).
    """
    use = can_fork() if parallel is None else parallel
    if not use or len(jobs) < 2:
        for job in jobs:
            job.action()
        return
    mine, theirs = split(jobs)
    ctx = multiprocessing.get_context("fork")
    receive, send = ctx.Pipe(duplex=False)
    helper = ctx.Process(target=_helper, args=(theirs, send, os.getpid()), daemon=True)
    helper.start()
    send.close()
    try:
        for job in mine:
            job.action()
    finally:
        try:
            report = receive.recv()
        except EOFError:
            report = None
            failed = True
        else:
            failed = False
        receive.close()
        helper.join()
        if failed:
            report = ("the helper's outputs", f"it ended without a report (exit {helper.exitcode})")
    if report is not None:
        label, text = report
        raise RuntimeError(f"writing {label} failed in the helper process:\n{text}")


def _can_leave_idle(policy: int, param: os.sched_param) -> bool:
    """Whether this process may return to ``policy`` after SCHED_IDLE, tried in a
    short-lived fork: an unprivileged process may not unless its RLIMIT_NICE
    allows its nice value (sched(7)), and a process that went idle and could not
    come back would run its jobs on idle time only."""
    pid = os.fork()
    if pid == 0:  # pragma: no cover - the child's coverage is not collected
        code = 1
        try:
            os.sched_setscheduler(0, os.SCHED_IDLE, os.sched_param(0))
            os.sched_setscheduler(0, policy, param)
            code = 0
        finally:
            os._exit(code)
    _, status = os.waitpid(pid, 0)
    return os.waitstatus_to_exitcode(status) == 0


@contextlib.contextmanager
def _idle_priority() -> Iterator[bool]:
    """Run the block under Linux's SCHED_IDLE policy (only on otherwise idle
    cores), then return to the policy the process had; yields whether it did.
    Where going idle is refused, or coming back would be (:func:`_can_leave_idle`),
    the block runs at the policy it has."""
    try:
        policy, param = os.sched_getscheduler(0), os.sched_getparam(0)
        if not _can_leave_idle(policy, param):
            raise PermissionError("SCHED_IDLE would be for good")
        os.sched_setscheduler(0, os.SCHED_IDLE, os.sched_param(0))
    except (AttributeError, OSError):  # not Linux, or refused
        yield False
        return
    try:
        yield True
    finally:
        with contextlib.suppress(OSError):
            os.sched_setscheduler(0, policy, param)


JobFactory = Callable[..., Sequence[Job]]
"""``factory(*args) -> jobs``: a module-level function (it is sent by name), so the
helper builds the same jobs from the same (pickled) arguments."""


def _serve(
    warm: Sequence[str],
    inbox: Connection,
    out: Connection,
    parent: int,
    theirs: Sequence[Connection],
) -> None:
    die_with_parent(parent)
    for conn in theirs:  # the parent's ends, inherited: else no EOF when it closes its own
        conn.close()
    signal.signal(signal.SIGINT, signal.SIG_IGN)  # Ctrl-C is the parent's to handle
    # The imports the jobs will need, and each module's ``warm_up()`` if it has one
    # (a first figure's set-up), while the parent computes: on idle time only. At
    # normal priority the import (half a second of CPU) took a core from the
    # simulation's own two processes and lengthened it by about as much.
    # Once the work is here, the rest is done at the normal policy, without warm-ups.
    with _idle_priority():
        for name in warm:
            if inbox.poll():
                break
            with contextlib.suppress(Exception):  # a job that needs it will say what is wrong
                module = importlib.import_module(name)
                if not inbox.poll():
                    getattr(module, "warm_up", lambda: None)()
    for name in warm:  # what was not imported above (at once where it was)
        with contextlib.suppress(Exception):
            importlib.import_module(name)
    label = "the outputs"
    try:
        while True:
            try:
                task = inbox.recv()
            except EOFError:
                break
            if task is None:
                break
            factory, args, labels = task
            label = "the outputs"
            report = _share_with_fork([j for j in factory(*args) if j.label in labels])
            out.send(report)
            if report is not None:
                out.close()
                os._exit(1)
    except BaseException:  # the failure goes back to the parent, named
        with contextlib.suppress(OSError):
            out.send((label, traceback.format_exc()))
        out.close()
        os._exit(1)
    out.close()
    os._exit(0)


class Helper:
    """A helper process forked now, before the work exists (module docstring).

    It imports ``warm`` (module names) at once, then runs the jobs it is sent:
    :meth:`run` builds ``factory(*args)`` here and there, runs the jobs named
    by the split here and the others in the helper, and returns when both are
    done. Use as a context manager; :meth:`start` gives None where no helper
    can be forked (:func:`can_fork`), and then :meth:`run` is not used.
    """

    def __init__(self, warm: Sequence[str] = ()) -> None:
        ctx = multiprocessing.get_context("fork")
        tasks_in, self._send = ctx.Pipe(duplex=False)  # tasks: here -> helper
        self._reports, reports_out = ctx.Pipe(duplex=False)  # reports: helper -> here
        self._process = ctx.Process(
            target=_serve,
            args=(tuple(warm), tasks_in, reports_out, os.getpid(), (self._send, self._reports)),
            daemon=True,
        )
        self._process.start()
        tasks_in.close()
        reports_out.close()
        self._alive = True

    @classmethod
    def start(cls, warm: Sequence[str] = ()) -> Helper | None:
        return cls(warm) if can_fork() else None

    def __enter__(self) -> Helper:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()

    def close(self) -> None:
        """End the helper (it finishes the job it is on first)."""
        if self._alive and self._process.is_alive():
            with contextlib.suppress(BrokenPipeError, OSError):  # it has just ended
                self._send.send(None)
        self._send.close()
        self._process.join()
        self._reports.close()

    def run(
        self,
        factory: JobFactory,
        args: tuple[object, ...],
        work: Sequence[Job],
        theirs: Sequence[str],
    ) -> None:
        """Run ``work`` (= ``factory(*args)``, built here): the jobs labelled in
        ``theirs`` in the helper, which builds the list again from the pickled
        arguments, the others here, at the same time.

        Where the helper cannot take its share (the arguments do not pickle, or it
        has died), every job runs by :func:`run_jobs` instead: the outputs are
        written either way.

        Raises:
            RuntimeError: a job in the helper failed (its label and traceback), or
                the helper died without a report.
            Exception: whatever a job here raised (after the helper's report).
        """
        labels = frozenset(theirs)
        if not labels:
            for job in work:
                job.action()
            return
        try:
            payload = ForkingPickler.dumps((factory, args, labels))
        except Exception:  # an argument that does not pickle: not the helper's work
            run_jobs(work)
            return
        try:
            if not self._alive:
                raise BrokenPipeError
            self._send.send_bytes(payload)
        except OSError:  # the helper has died: its reason went to stderr
            self._alive = False
            run_jobs(work)
            return
        try:
            for job in work:
                if job.label not in labels:
                    job.action()
        finally:
            try:
                report = self._reports.recv()
            except EOFError:
                self._alive = False
                self._process.join(timeout=5.0)
                code = self._process.exitcode
                report = ("the helper's outputs", f"it ended without a report (exit {code})")
        if report is not None:
            self._alive = False
            label, text = report
            raise RuntimeError(f"writing {label} failed in the helper process:\n{text}")
