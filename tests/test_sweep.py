"""The sweep's job queue (torchrl_bies/sweep.py) with stand-in jobs: order, failures, resume."""
import sys

import pytest

from torchrl_bies.sweep import Job, queue_status, run_queue


def _job(tmp_path, name, kind="runs", after=None, seconds=0.0, exit_code=0, product=True):
    """A stand-in job: appends its name to ``started.txt``, sleeps, makes its product, exits."""
    code = (f"import time; open({str(tmp_path / 'started.txt')!r}, 'a').write({name!r} + '\\n'); "
            f"time.sleep({seconds}); print('last line of {name}')"
            + (f"; open({str(tmp_path / name)!r}, 'w').close()" if product else "")
            + f"; raise SystemExit({exit_code})")
    return Job(kind, [sys.executable, "-c", code], tmp_path / name, tmp_path / "logs" / f"{name}.log",
               after=None if after is None else after.done)


def _started(tmp_path):
    return (tmp_path / "started.txt").read_text().split()


def test_a_finished_smdp_s_runs_start_before_the_next_smdp(tmp_path):
    """Two slots: S-MDPs a and b start (a's run cannot yet); a ends first, and its run goes before S-MDP c,
    though c comes first among the jobs that were ready at the start."""
    a = _job(tmp_path, "smdp_a", "S-MDP", seconds=0.0)
    b = _job(tmp_path, "smdp_b", "S-MDP", seconds=3.0)
    c = _job(tmp_path, "smdp_c", "S-MDP")
    jobs = [a, _job(tmp_path, "run_a", after=a), b, _job(tmp_path, "run_b", after=b), c]
    ended = [job.done.name for job, rc, _ in run_queue(jobs, n_jobs=2, threads=1)]
    started = _started(tmp_path)
    assert started[:2] == ["smdp_a", "smdp_b"] or started[:2] == ["smdp_b", "smdp_a"]
    assert started[2:] == ["run_a", "smdp_c", "run_b"]
    assert ended[0] == "smdp_a" and ended[-1] == "run_b"  # yielded as they end, not in list order
    assert all(job.finished for job in jobs)
    assert "last line of run_b" in (tmp_path / "logs" / "run_b.log").read_text()


def test_a_failed_prerequisite_skips_its_chain_and_the_rest_goes_on(tmp_path):
    bad = _job(tmp_path, "smdp_bad", "S-MDP", exit_code=3, product=False)
    run_bad = _job(tmp_path, "run_bad", after=bad)
    after_run_bad = _job(tmp_path, "after_run_bad", after=run_bad)
    good = _job(tmp_path, "smdp_good", "S-MDP")
    run_good = _job(tmp_path, "run_good", after=good)
    skipped = []
    ended = {job.done.name: rc for job, rc, _ in run_queue([bad, run_bad, after_run_bad, good, run_good], n_jobs=1,
                                                          threads=1, on_skip=skipped.append)}
    assert ended == {"smdp_bad": 3, "smdp_good": 0, "run_good": 0}
    assert [job.done.name for job in skipped] == ["run_bad", "after_run_bad"]
    assert "run_bad" not in _started(tmp_path)


def test_exit_zero_without_its_product_is_a_failure(tmp_path):
    job = _job(tmp_path, "silent", product=False)
    assert [rc for _, rc, _ in run_queue([job], n_jobs=1, threads=1)] == [1]


def test_rerun_skips_finished_jobs_and_runs_only_the_rest(tmp_path):
    first, second = _job(tmp_path, "first", "S-MDP"), _job(tmp_path, "second")
    first.done.touch()
    assert [job.done.name for job, _, _ in run_queue([first, second], n_jobs=2, threads=1)] == ["second"]
    assert _started(tmp_path) == ["second"]
    assert [state for _, state in queue_status([first, second])] == ["finished", "finished"]


def test_status_shows_the_last_log_line_of_a_started_job(tmp_path):
    job = _job(tmp_path, "half")
    job.log.parent.mkdir()
    job.log.write_text("S-MDP epoch 1/40\n"
                       "[2026-12-15 08:52:42,143][torchrl_bies.models.trainer][INFO] - S-MDP epoch 2/40\n\n")
    assert queue_status([job, _job(tmp_path, "later")]) == [(job, "started: S-MDP epoch 2/40"),
                                                             (_job(tmp_path, "later"), "pending")]


def test_bad_queues_are_refused_before_anything_runs(tmp_path):
    orphan = Job("runs", [sys.executable, "-c", "pass"], tmp_path / "run", tmp_path / "run.log",
                 after=tmp_path / "no_such_model")
    with pytest.raises(ValueError, match="need a product no job makes"):
        list(run_queue([orphan], n_jobs=1, threads=1))
    with pytest.raises(ValueError, match="n_jobs must be ≥ 1, got 0"):
        list(run_queue([], n_jobs=0, threads=1))
    assert not (tmp_path / "run.log").exists()


def test_each_job_gets_the_threads_it_is_given(tmp_path):
    code = f"import os; open({str(tmp_path / 'threads')!r}, 'w').write(os.environ['OMP_NUM_THREADS'])"
    job = Job("runs", [sys.executable, "-c", code], tmp_path / "threads", tmp_path / "t.log")
    list(run_queue([job], n_jobs=1, threads=3))
    assert (tmp_path / "threads").read_text() == "3"
