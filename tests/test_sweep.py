"""The sweep's job queue (torchrl_bies/sweep.py) with stand-in jobs: order, failures, resume, clean exit."""
import os
import sys
import time

import pytest

from torchrl_bies.sweep import Job, queue_status, run_queue, time_left


def _job(tmp_path, name, kind="runs", after=None, exit_code=0, product=True, wait_for=None, sleep=0.0):
    """A stand-in job: appends ``start <name>`` to ``events.txt``, waits until the file ``wait_for`` exists
    (if given) and ``sleep`` seconds, makes its product, appends ``end <name>``, exits with ``exit_code``."""
    events = str(tmp_path / "events.txt")
    code = "\n".join([
        "import os, time",
        f"open({events!r}, 'a').write('start {name}\\n')",
        f"open({str(tmp_path / (name + '.pid'))!r}, 'w').write(str(os.getpid()))",
        f"while {wait_for is not None} and not os.path.exists({str(wait_for)!r}): time.sleep(0.05)",
        f"time.sleep({sleep})",
        f"print('last line of {name}')",
        f"if {product}: open({str(tmp_path / name)!r}, 'w').close()",
        f"open({events!r}, 'a').write('end {name}\\n')",
        f"raise SystemExit({exit_code})"])
    return Job(kind, [sys.executable, "-c", code], tmp_path / name, tmp_path / "logs" / f"{name}.log",
               after=None if after is None else after.done)


def _events(tmp_path):
    path = tmp_path / "events.txt"
    return path.read_text().splitlines() if path.exists() else []


def test_a_finished_smdp_s_runs_start_before_the_next_smdp(tmp_path):
    """Two slots: S-MDPs a and b start (a's run cannot yet); when a ends its run goes before S-MDP c, though c
    comes first among the jobs that were ready at the start. b waits for smdp_c's product, so the order does not
    depend on timing."""
    a = _job(tmp_path, "smdp_a", "S-MDP")
    run_a = _job(tmp_path, "run_a", after=a)
    b = _job(tmp_path, "smdp_b", "S-MDP", wait_for=tmp_path / "smdp_c")
    c = _job(tmp_path, "smdp_c", "S-MDP")
    jobs = [a, run_a, b, _job(tmp_path, "run_b", after=b), c]
    ended = [job.done.name for job, rc, _ in run_queue(jobs, n_jobs=2, threads=1, poll=0.02)]
    starts = [e.split()[1] for e in _events(tmp_path) if e.startswith("start")]
    assert sorted(starts[:2]) == ["smdp_a", "smdp_b"] and starts[2:] == ["run_a", "smdp_c", "run_b"]
    assert ended.index("smdp_a") < ended.index("smdp_b") and ended[-1] == "run_b"  # in the order they end
    assert all(job.finished for job in jobs)
    assert "last line of run_b" in (tmp_path / "logs" / "run_b.log").read_text()


def test_a_failed_prerequisite_skips_its_chain_at_once_and_the_rest_goes_on(tmp_path):
    """smdp_bad fails: run_bad and the job after it are skipped before smdp_good starts (not at the end of the
    queue), and smdp_good's run still runs."""
    bad = _job(tmp_path, "smdp_bad", "S-MDP", exit_code=3, product=False)
    run_bad = _job(tmp_path, "run_bad", after=bad)
    after_run_bad = _job(tmp_path, "after_run_bad", after=run_bad)
    good = _job(tmp_path, "smdp_good", "S-MDP")
    run_good = _job(tmp_path, "run_good", after=good)
    skipped = []

    def on_skip(job, why):
        skipped.append((job.done.name, why, [e for e in _events(tmp_path) if "good" in e]))

    ended = {job.done.name: rc for job, rc, _ in run_queue([bad, run_bad, after_run_bad, good, run_good], n_jobs=1,
                                                          threads=1, on_skip=on_skip, poll=0.02)}
    assert ended == {"smdp_bad": 3, "smdp_good": 0, "run_good": 0}
    assert [(name, events) for name, _, events in skipped] == [("run_bad", []), ("after_run_bad", [])]
    assert "smdp_bad" in skipped[0][1] and "run_bad" in skipped[1][1]
    assert not any("run_bad" in e for e in _events(tmp_path))


def test_the_product_decides_whether_a_job_finished(tmp_path):
    """Exit 0 without the product is a failure; exit non-zero with it counts as finished (its run goes on)."""
    silent = _job(tmp_path, "silent", "S-MDP", product=False)
    skipped = []
    ended = [(job.done.name, rc, job.finished) for job, rc, _ in
             run_queue([silent, _job(tmp_path, "after_silent", after=silent)], n_jobs=1, threads=1, poll=0.02,
                       on_skip=lambda job, why: skipped.append(job.done.name))]
    assert ended == [("silent", 0, False)] and skipped == ["after_silent"]
    crashed_late = _job(tmp_path, "crashed_late", "S-MDP", exit_code=2)
    ended = {job.done.name: rc for job, rc, _ in
             run_queue([crashed_late, _job(tmp_path, "its_run", after=crashed_late)], n_jobs=1, threads=1, poll=0.02)}
    assert ended == {"crashed_late": 2, "its_run": 0}


def test_a_job_that_cannot_start_fails_alone(tmp_path):
    broken = Job("S-MDP", [str(tmp_path / "no_such_program")], tmp_path / "broken", tmp_path / "logs" / "broken.log")
    fine = _job(tmp_path, "fine")
    ended = {job.done.name: rc for job, rc, _ in run_queue([broken, fine], n_jobs=1, threads=1, poll=0.02)}
    assert ended == {"broken": 127, "fine": 0}
    assert "cannot start" in broken.log.read_text()


def test_leaving_the_queue_early_terminates_the_running_jobs(tmp_path):
    """The caller stops after the first job ends (closing the generator, as an exception or a signal handler's
    SystemExit would): the long job still running is terminated, not left behind, and within seconds."""
    quick, slow = _job(tmp_path, "quick"), _job(tmp_path, "slow", sleep=60)
    queue = run_queue([quick, slow], n_jobs=2, threads=1, poll=0.02)
    assert next(queue)[0] is quick
    while not (tmp_path / "slow.pid").is_file() or not (tmp_path / "slow.pid").read_text():
        time.sleep(0.05)
    pid = int((tmp_path / "slow.pid").read_text())
    t0 = time.monotonic()
    queue.close()
    assert time.monotonic() - t0 < 15
    with pytest.raises(ProcessLookupError):
        os.kill(pid, 0)
    assert not slow.finished


def test_rerun_skips_finished_jobs_and_a_product_made_meanwhile(tmp_path):
    first, second, third = _job(tmp_path, "first", "S-MDP"), _job(tmp_path, "second"), _job(tmp_path, "third")
    first.done.touch()
    made_meanwhile = _job(tmp_path, "made_meanwhile", wait_for=tmp_path / "never")  # would hang if it ran
    queue = run_queue([first, second, made_meanwhile, third], n_jobs=1, threads=1, poll=0.02)
    assert next(queue)[0] is second
    made_meanwhile.done.touch()  # another sweep finished it while it waited
    assert [(job.done.name, seconds) for job, _, seconds in queue][0] == ("made_meanwhile", 0.0)
    assert [e for e in _events(tmp_path) if e.startswith("start")] == ["start second", "start third"]
    assert [state for _, state in queue_status([first, second, third])] == ["finished"] * 3


def test_status_shows_the_last_log_line_of_an_unfinished_job(tmp_path):
    job = _job(tmp_path, "half")
    job.log.parent.mkdir()
    job.log.write_text("S-MDP epoch 1/40\n"
                       "[2026-12-15 08:52:42,143][torchrl_bies.models.trainer][INFO] - S-MDP epoch 2/40\n\n")
    assert queue_status([job, _job(tmp_path, "later")]) == [(job, "unfinished: S-MDP epoch 2/40"),
                                                             (_job(tmp_path, "later"), "pending")]


def test_bad_queues_are_refused_before_anything_runs(tmp_path):
    orphan = Job("runs", [sys.executable, "-c", "pass"], tmp_path / "run", tmp_path / "run.log",
                 after=tmp_path / "no_such_model")
    with pytest.raises(ValueError, match="need a product no job makes"):
        list(run_queue([orphan], n_jobs=1, threads=1))
    with pytest.raises(ValueError, match="n_jobs must be ≥ 1, got 0"):
        list(run_queue([], n_jobs=0, threads=1))
    twice = _job(tmp_path, "twice")
    with pytest.raises(ValueError, match="two jobs make the same product"):
        list(run_queue([twice, twice], n_jobs=2, threads=1))
    assert not (tmp_path / "run.log").exists() and not _events(tmp_path)


def test_each_job_gets_the_threads_it_is_given(tmp_path):
    code = f"import os; open({str(tmp_path / 'threads')!r}, 'w').write(os.environ['OMP_NUM_THREADS'])"
    job = Job("runs", [sys.executable, "-c", code], tmp_path / "threads", tmp_path / "t.log")
    list(run_queue([job], n_jobs=1, threads=3, poll=0.02))
    assert (tmp_path / "threads").read_text() == "3"


def test_time_left_goes_by_the_most_similar_finished_jobs():
    """The longest shared key prefix decides (task, then env, then method, then kind), each level giving another
    median here; the median, not the mean, of the matches; the slots divide the sum, but one job does not split;
    a kind nothing finished of cannot be estimated."""
    timed = [(("runs", "bies", "hopper", "medium"), 100.0), (("runs", "bies", "hopper", "medium"), 120.0),
             (("runs", "bies", "hopper", "medium"), 900.0), (("runs", "bies", "hopper", "random"), 700.0),
             (("runs", "bies", "walker2d", "medium"), 500.0), (("runs", "bc", "hopper", "medium"), 20.0),
             (("S-MDP", "medium", "hopper"), 4000.0)]
    assert time_left([("runs", "bies", "hopper", "medium")], timed, n_jobs=1) == 120.0  # its task's (mean: 373)
    assert time_left([("runs", "bies", "hopper", "expert")], timed, n_jobs=1) == 410.0  # its env's: 100 120 700 900
    assert time_left([("runs", "bies", "halfcheetah", "medium")], timed, n_jobs=1) == 500.0  # its method's
    assert time_left([("runs", "es_wp", "hopper", "medium")], timed, n_jobs=1) == 310.0  # every run's
    assert time_left([("S-MDP", "mixed", "walker2d")] * 3 + [("runs", "bc", "hopper", "medium")], timed,
                     n_jobs=2) == (3 * 4000.0 + 20.0) / 2
    assert time_left([("S-MDP", "mixed", "walker2d"), ("runs", "bc", "hopper", "medium")], timed,
                     n_jobs=4) == 4000.0  # the S-MDP alone takes longer than the work spread over 4 slots
    assert time_left([], timed, n_jobs=2) == 0.0
    assert time_left([("S-MDP", "medium", "hopper")], [(("runs", "bc"), 20.0)], n_jobs=1) is None
    with pytest.raises(ValueError, match="n_jobs"):
        time_left([], timed, n_jobs=0)
