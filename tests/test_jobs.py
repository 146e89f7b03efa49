"""Output jobs on two processes: the split, the outputs, and the failures named."""

from __future__ import annotations

import os
import time
from collections.abc import Callable
from pathlib import Path

import pytest

from flexfollow import jobs
from flexfollow.jobs import Helper, Job, run_jobs, split

needs_fork = pytest.mark.skipif(not jobs.can_fork(), reason="needs fork and two cores (Linux)")


def _write(path: Path, text: str) -> None:
    path.write_text(f"{text} from {os.getpid()}")


def test_split_puts_the_longest_first_into_the_lighter_share() -> None:
    work = [Job(str(c), c, lambda: None) for c in (0.2, 0.5, 0.1, 0.4, 0.3)]
    mine, theirs = split(work)
    assert [j.cost for j in mine] == [0.5, 0.2, 0.1]
    assert [j.cost for j in theirs] == [0.4, 0.3]
    assert sorted(j.label for j in mine + theirs) == sorted(j.label for j in work)


@needs_fork
def test_both_processes_write_their_share(tmp_path: Path) -> None:
    work = [
        Job(f"f{i}", 1.0, lambda i=i: _write(tmp_path / f"f{i}.txt", str(i)))  # type: ignore[misc]
        for i in range(4)
    ]
    run_jobs(work)
    texts = [(tmp_path / f"f{i}.txt").read_text() for i in range(4)]
    assert [t.split()[0] for t in texts] == ["0", "1", "2", "3"]
    pids = {t.split()[-1] for t in texts}
    assert str(os.getpid()) in pids and len(pids) == 2  # half of them in the helper


@needs_fork
def test_a_failure_in_the_helper_names_the_job(tmp_path: Path) -> None:
    def boom() -> None:
        raise ValueError("no room on the disk")

    work = [
        Job("big.png", 1.0, lambda: _write(tmp_path / "a.txt", "a")),
        Job("tiny.csv", 0.5, boom),
    ]
    with pytest.raises(RuntimeError, match=r"(?s)writing tiny\.csv failed.*no room on the disk"):
        run_jobs(work)
    assert (tmp_path / "a.txt").exists()  # this process's share was still written


@needs_fork
def test_a_failure_here_is_raised_after_the_helper_has_finished(tmp_path: Path) -> None:
    def boom() -> None:
        raise OSError("read-only folder")

    work = [Job("here", 1.0, boom), Job("there", 0.5, lambda: _write(tmp_path / "b.txt", "b"))]
    with pytest.raises(OSError, match="read-only folder"):
        run_jobs(work)
    assert (tmp_path / "b.txt").exists()


def test_serial_runs_every_job_here_in_order(tmp_path: Path) -> None:
    order: list[str] = []
    run_jobs([Job(x, 1.0, lambda x=x: order.append(x)) for x in "abc"], parallel=False)  # type: ignore[misc]
    assert order == ["a", "b", "c"]


def _pid_jobs(folder: str, n: int) -> list[Job]:
    """A job factory for Helper.run (module level: it is sent by name)."""
    return [
        Job(f"f{i}", 1.0, lambda i=i: _write(Path(folder) / f"f{i}.txt", str(i))) for i in range(n)
    ]  # type: ignore[misc]


def _failing_jobs(folder: str) -> list[Job]:
    def boom() -> None:
        raise ValueError("no room on the disk")

    return [Job("here.txt", 1.0, lambda: _write(Path(folder) / "here.txt", "x")),
            Job("there.png", 1.0, boom)]  # fmt: skip


@needs_fork
def test_a_helper_forked_early_runs_its_share_of_jobs_sent_later(tmp_path: Path) -> None:
    """Helper: forked (and warmed with an import) before the work exists; each run
    splits the jobs by label, the helper's share written by the helper and a fork
    of it (one job each: two processes other than this one)."""
    with Helper(["json"]) as helper:
        for round_ in range(2):  # one helper serves several runs (a scenario's variants)
            folder = tmp_path / str(round_)
            folder.mkdir()
            args = (str(folder), 4)
            helper.run(_pid_jobs, args, _pid_jobs(*args), ["f1", "f3"])
            texts = {i: (folder / f"f{i}.txt").read_text().split() for i in range(4)}
            assert [texts[i][0] for i in range(4)] == ["0", "1", "2", "3"]
            assert {texts[i][-1] for i in (0, 2)} == {str(os.getpid())}
            there = {texts[i][-1] for i in (1, 3)}
            assert len(there) == 2 and str(os.getpid()) not in there


@needs_fork
def test_a_failure_in_the_early_helper_names_the_job(tmp_path: Path) -> None:
    helper = Helper()
    try:
        with pytest.raises(
            RuntimeError, match=r"(?s)writing there\.png failed.*no room on the disk"
        ):
            helper.run(_failing_jobs, (str(tmp_path),), _failing_jobs(str(tmp_path)), ["there.png"])
        assert (tmp_path / "here.txt").exists()  # this process's share was still written
    finally:
        helper.close()


def _three_jobs_one_failing(folder: str, how: str) -> list[Job]:
    """here.txt for this process, big.png and small.png for the helper, which keeps
    the costlier and forks for the other; small.png notes its pid, then fails:
    ``how`` = "raise" (an exception) or "exit" (dies without a report)."""

    def fail() -> None:
        _write(Path(folder) / "small.pid", "small")
        if how == "exit":
            os._exit(3)  # no report at all: a crash in native code, an OOM kill
        raise ValueError("the font cache is unreadable")

    return [Job("here.txt", 1.0, lambda: _write(Path(folder) / "here.txt", "x")),
            Job("big.png", 2.0, lambda: _write(Path(folder) / "big.png", "y")),
            Job("small.png", 1.0, fail)]  # fmt: skip


@needs_fork
def test_a_fork_that_dies_without_a_report_is_named_with_its_exit_code(tmp_path: Path) -> None:
    """The helper draws big.png and forks for small.png; the fork dies silently: the
    helper says so, naming the fork's jobs and its exit code (before, the helper
    itself died and the report named no file)."""
    folder = str(tmp_path)
    with Helper() as helper:
        with pytest.raises(
            RuntimeError, match=r"(?s)writing small\.png failed.*without a report \(exit 3\)"
        ):
            args = (folder, "exit")
            helper.run(_three_jobs_one_failing, args, _three_jobs_one_failing(*args),
                       ["big.png", "small.png"])  # fmt: skip
        assert (tmp_path / "big.png").exists() and (tmp_path / "here.txt").exists()


@needs_fork
def test_a_failure_in_the_helpers_fork_names_the_job(tmp_path: Path) -> None:
    """The helper keeps the costlier figure and forks for the other: the fork's
    failure comes back with its label, and the other outputs are still written,
    each of the three jobs in its own process."""
    folder = str(tmp_path)
    args = (folder, "raise")
    with (
        Helper() as helper,
        pytest.raises(
            RuntimeError, match=r"(?s)writing small\.png failed.*the font cache is unreadable"
        ),
    ):
        helper.run(_three_jobs_one_failing, args, _three_jobs_one_failing(*args),
                   ["big.png", "small.png"])  # fmt: skip
    pids = {n: (tmp_path / n).read_text().split()[-1] for n in ("here.txt", "big.png", "small.pid")}
    assert len(set(pids.values())) == 3, pids


@needs_fork
def test_a_dead_helper_or_unpicklable_arguments_still_write_every_output(tmp_path: Path) -> None:
    """Where the early helper cannot take its share, run_jobs writes every job."""
    helper = Helper()
    try:
        helper._process.kill()  # the helper is gone before the work exists
        helper._process.join()
        args = (str(tmp_path), 4)
        helper.run(_pid_jobs, args, _pid_jobs(*args), ["f1", "f3"])
        assert all((tmp_path / f"f{i}.txt").exists() for i in range(4))
        sub = tmp_path / "b"
        sub.mkdir()
        unpicklable = (str(sub), 2, lambda: None)  # a lambda does not pickle
        helper.run(_pid_jobs_extra, unpicklable, _pid_jobs_extra(*unpicklable), ["f1"])
        assert all((sub / f"f{i}.txt").exists() for i in range(2))
    finally:
        helper.close()


def _pid_jobs_extra(folder: str, n: int, _extra: object) -> list[Job]:
    return _pid_jobs(folder, n)


def _policy_jobs(folder: str) -> list[Job]:
    def record() -> None:
        (Path(folder) / "job.txt").write_text(str(os.sched_getscheduler(0)))

    return [Job("here", 1.0, lambda: None), Job("policy", 1.0, record)]


def _leaves_idle() -> bool:
    return jobs._can_leave_idle(os.sched_getscheduler(0), os.sched_getparam(0))


@needs_fork
def test_the_helper_warms_up_on_idle_time_and_works_at_normal_priority(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    """The early helper imports its modules and runs their ``warm_up()`` under
    SCHED_IDLE (it must not take a core from the simulation), then runs its jobs
    under the policy it had (the outputs are then the critical path). Where this
    process could not come back from SCHED_IDLE, the helper never goes idle."""
    module = tmp_path / "warm_probe.py"
    module.write_text(
        "import os, pathlib\n"
        f"OUT = pathlib.Path({str(tmp_path)!r})\n"
        "(OUT / 'import.txt').write_text(str(os.sched_getscheduler(0)))\n"
        "def warm_up():\n"
        "    (OUT / 'warm.txt').write_text(str(os.sched_getscheduler(0)))\n"
    )
    monkeypatch.syspath_prepend(str(tmp_path))
    before = os.sched_getscheduler(0)
    idle = os.SCHED_IDLE if _leaves_idle() else before
    with Helper(["warm_probe"]) as helper:
        deadline = time.monotonic() + 60.0
        while not (tmp_path / "warm.txt").exists() and time.monotonic() < deadline:
            time.sleep(0.01)  # the work comes once the warm-up is done
        assert (tmp_path / "warm.txt").exists(), "the helper did not warm up within 60 s"
        helper.run(_policy_jobs, (str(tmp_path),), _policy_jobs(str(tmp_path)), ["policy"])
    assert int((tmp_path / "import.txt").read_text()) == idle
    assert int((tmp_path / "warm.txt").read_text()) == idle
    assert int((tmp_path / "job.txt").read_text()) == before
    assert os.sched_getscheduler(0) == before  # this process untouched


@needs_fork
def test_work_that_arrives_during_the_imports_skips_the_warm_up(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    (tmp_path / "slow_probe.py").write_text(
        "import pathlib, time\n"
        "time.sleep(0.5)\n"
        f"OUT = pathlib.Path({str(tmp_path)!r})\n"
        "def warm_up():\n"
        "    (OUT / 'warm.txt').write_text('warmed')\n"
    )
    monkeypatch.syspath_prepend(str(tmp_path))
    with Helper(["slow_probe"]) as helper:  # the work is sent while it imports
        helper.run(_policy_jobs, (str(tmp_path),), _policy_jobs(str(tmp_path)), ["policy"])
    assert (tmp_path / "job.txt").exists()
    assert not (tmp_path / "warm.txt").exists()


def _in_child(check: Callable[[], bool]) -> bool:
    """``check()`` in a forked child (policies changed there stay there)."""
    pid = os.fork()
    if pid == 0:
        code = 1
        try:
            code = 0 if check() else 2
        finally:
            os._exit(code)
    _, status = os.waitpid(pid, 0)
    return os.waitstatus_to_exitcode(status) == 0


@pytest.mark.skipif(not hasattr(os, "SCHED_IDLE"), reason="SCHED_IDLE is Linux's")
def test_idle_priority_returns_to_the_policy_it_found() -> None:
    before = os.sched_getscheduler(0)
    idle = os.SCHED_IDLE if _leaves_idle() else before

    def check() -> bool:
        with jobs._idle_priority() as went:
            inside = os.sched_getscheduler(0)
        return (went, inside, os.sched_getscheduler(0)) == (idle != before, idle, before)

    assert _in_child(check)


@pytest.mark.skipif(not hasattr(os, "SCHED_IDLE"), reason="SCHED_IDLE is Linux's")
def test_a_process_that_could_not_come_back_never_goes_idle(
    monkeypatch: pytest.MonkeyPatch,
) -> None:
    monkeypatch.setattr(jobs, "_can_leave_idle", lambda policy, param: False)
    before = os.sched_getscheduler(0)

    def check() -> bool:
        with jobs._idle_priority() as went:
            inside = os.sched_getscheduler(0)
        return not went and inside == before

    assert _in_child(check)
