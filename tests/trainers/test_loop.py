"""ESLoop's metrics.csv: one line appended per iteration, never the whole file again; a resume after a kill
between the checkpoint and the CSV line (or during the line) leaves every iteration in it exactly once."""
import csv
import functools
import os

import pytest
import torch

from torchrl_bies.checkpoint import AppendedCsv, write_csv
from torchrl_bies.trainers.loop import CSV_FIELDS


def _iterations(path):
    with open(path, newline="") as f:
        return [int(r["iteration"]) for r in csv.DictReader(f)]


def _as_written(rows, tmp_path, fieldnames=None):
    """The text write_csv gives ``rows``: what the appended file must equal."""
    write_csv(rows, tmp_path / "expected.csv", fieldnames)
    return (tmp_path / "expected.csv").read_text()


def test_each_iteration_appends_its_row_to_the_same_file(tmp_path, make_loop):
    loop = make_loop(tmp_path / "run")
    path = tmp_path / "run" / "metrics.csv"
    loop.run(1)
    inode = os.stat(path).st_ino  # an atomic rewrite is a new file (os.replace), an append the same one
    for n in (2, 3, 4):
        loop.run(n)
        assert os.stat(path).st_ino == inode and _iterations(path) == list(range(1, n + 1))
    assert path.read_text() == _as_written(loop.history, tmp_path, CSV_FIELDS)


@pytest.mark.parametrize("kill", ["stray row", "missing row", "half a row"])
def test_a_resume_after_a_kill_between_checkpoint_and_csv_has_each_row_once(tmp_path, make_loop, kill):
    """Killed after iteration N's checkpoint: the CSV holds one row too many (a line of an iteration the
    checkpoint never recorded), one too few, or a torn line; resumed to N + k, it holds rows 1..N+k once."""
    run, n = tmp_path / "run", 3
    make_loop(tmp_path / "clean").run(n)  # the same two pieces, not killed
    make_loop(tmp_path / "clean").run(5)
    make_loop(run).run(n)
    path = run / "metrics.csv"
    lines = path.read_text().splitlines(keepends=True)
    if kill == "stray row":
        path.write_text("".join(lines) + lines[-1].replace(f"{n},", f"{n + 1},", 1))
    elif kill == "missing row":
        path.write_text("".join(lines[:-1]))
    else:
        path.write_text("".join(lines) + lines[-1][:10])
    assert _iterations(path) != list(range(1, n + 1))
    resumed = make_loop(run)
    resumed.resume()
    assert _iterations(path) == list(range(1, n + 1))  # the checkpoint's rows, before any new iteration
    resumed.run(5)
    assert _iterations(path) == [1, 2, 3, 4, 5]
    assert path.read_text() == _as_written(resumed.history, tmp_path, CSV_FIELDS)
    with open(tmp_path / "clean" / "metrics.csv", newline="") as a, open(path, newline="") as b:
        strip = lambda rows: [{k: v for k, v in r.items() if k != "wall_time_s"} for r in rows]  # noqa: E731
        assert strip(csv.DictReader(a)) == strip(csv.DictReader(b))  # the rows of the run not killed


def test_a_finished_run_resumed_gets_its_missing_last_row(tmp_path, make_loop):
    make_loop(tmp_path / "run").run(2)
    path = tmp_path / "run" / "metrics.csv"
    path.write_text("".join(path.read_text().splitlines(keepends=True)[:-1]))  # killed after the last checkpoint
    make_loop(tmp_path / "run").run(2)  # nothing left to run
    assert _iterations(path) == [1, 2]


def test_appended_csv_equals_write_csv_as_rows_and_columns_come(tmp_path):
    """Without fixed columns a later row may bring a column (a resumed run of a newer version): the header
    grows and the file is rewritten; otherwise rows are appended. The file is always write_csv's text."""
    path = tmp_path / "m.csv"
    out = AppendedCsv(path)
    rows = []
    for row in ({"epoch": 1, "loss": 0.5}, {"epoch": 2, "loss": 0.4}, {"epoch": 3, "eval_length": 1000.0},
                {"epoch": 4, "loss": 0.3, "alpha": 0.1}, {"epoch": 5}):
        rows.append(row)
        out.sync(rows)
        assert path.read_text() == _as_written(rows, tmp_path)
    rows.pop()  # rows taken back (another history loaded): rewritten
    out.sync(rows)
    assert path.read_text() == _as_written(rows, tmp_path)
    fixed = AppendedCsv(tmp_path / "f.csv", ["epoch", "loss"])
    fixed.sync(rows)  # columns not in fieldnames are left out, as write_csv leaves them
    assert (tmp_path / "f.csv").read_text() == _as_written(rows, tmp_path, ["epoch", "loss"])


def test_the_checkpoint_counts_the_history_rows_and_history_jsonl_holds_them(tmp_path, make_loop):
    """checkpoint.pt is rewritten every iteration without the rows (O(n) bytes of history per run, not
    O(n²)); history.jsonl grows by one line per iteration, in place, and gives the rows back exactly."""
    import torch

    loop = make_loop(tmp_path / "run")
    loop.run(1)
    path = tmp_path / "run" / "history.jsonl"
    inode = os.stat(path).st_ino
    sizes = []
    for n in (2, 3, 4):
        loop.run(n)
        state = torch.load(tmp_path / "run" / "checkpoint.pt", weights_only=True)
        assert state["rows"] == n and "history" not in state
        assert os.stat(path).st_ino == inode and len(path.read_text().splitlines()) == n
        sizes.append(os.path.getsize(tmp_path / "run" / "checkpoint.pt"))
    assert sizes[-1] - sizes[0] < 2000  # (the population clouds, every other iteration, are what grows)
    resumed = make_loop(tmp_path / "run")
    resumed.resume()
    assert resumed.history == loop.history  # ints as ints, floats to the bit, None as None


def test_a_kill_between_the_history_line_and_the_checkpoint_drops_the_line(tmp_path, make_loop):
    """The rows' lines go first, the checkpoint that counts them second: killed in between, the file holds
    one row too many (or half of one), which the resumed run drops before recomputing that iteration."""
    make_loop(tmp_path / "clean").run(3)  # the same two pieces, not killed (a run's last iteration is scored)
    make_loop(tmp_path / "clean").run(4)
    run = tmp_path / "run"
    make_loop(run).run(3)
    path = run / "history.jsonl"
    lines = path.read_text().splitlines(keepends=True)
    path.write_text("".join(lines) + lines[-1].replace('"iteration": 3', '"iteration": 4') + lines[-1][:7])
    resumed = make_loop(run)
    resumed.run(4)
    strip = lambda rows: [{k: v for k, v in r.items() if k != "wall_time_s"} for r in rows]  # noqa: E731
    clean = make_loop(tmp_path / "clean")
    clean.resume()
    assert [r["iteration"] for r in resumed.history] == [1, 2, 3, 4]
    assert strip(resumed.history) == strip(clean.history)
    assert len(path.read_text().splitlines()) == 4


def test_a_history_file_shorter_than_its_checkpoint_is_refused_in_one_line(tmp_path, make_loop):
    from torchrl_bies.checkpoint import CheckpointError

    make_loop(tmp_path / "run").run(3)
    path = tmp_path / "run" / "history.jsonl"
    path.write_text("".join(path.read_text().splitlines(keepends=True)[:2]))
    with pytest.raises(CheckpointError, match=r"history.jsonl holds 2 rows, its checkpoint 3: restore the file"):
        make_loop(tmp_path / "run").run(4)


def test_ask_and_tell_alternate(tmp_path, make_loop):
    loop = make_loop(tmp_path / "run")
    with pytest.raises(RuntimeError, match="ask\\(\\) for a population first"):
        loop.tell({})
    population = loop.ask(2)
    assert population.iteration == 0 and population.candidates.shape[0] == loop.searcher.population_size
    with pytest.raises(RuntimeError, match="was not told yet"):
        loop.ask(2)
    row = loop.tell(population.objectives)
    assert row["iteration"] == 1 and loop.step(2)["iteration"] == 2
    with pytest.raises(RuntimeError, match="already has 2 of 2 iterations"):
        loop.ask(2)


def _numbers(loop):
    """A run's record without its wall times, and its θ."""
    return [{k: v for k, v in row.items() if k != "wall_time_s"} for row in loop.history], loop.searcher.theta.clone()


def test_theta_beside_the_next_population_keeps_every_number_and_the_exact_resume(tmp_path, make_loop, monkeypatch):
    """Each tell scores θ in the next population's rollout (``SMDPProblem.evaluate_with_theta``): θ alone only
    at the last iteration; the record and θ are those of θ scored alone; a run killed with the next population
    evaluated and not told resumes from before its draws, to the same numbers. (Layers 16 wide: at 8, MKL's
    small-matrix kernels give a tile other bits in a larger batch, and the loop scores θ alone.)"""
    make = functools.partial(make_loop, hidden=(16,))
    merged = make(tmp_path / "merged")
    alone_calls = []
    evaluate_theta = merged.problem.evaluate_theta
    monkeypatch.setattr(merged.problem, "evaluate_theta", lambda t: alone_calls.append(1) or evaluate_theta(t))
    merged.run(5)
    assert len(alone_calls) == 1  # the last iteration's θ: there is no next population

    killed = make(tmp_path / "killed")
    killed.step(5), killed.step(5)  # iteration 3's population evaluated by the second tell, then the kill
    assert killed._ahead is not None
    resumed = make(tmp_path / "killed")
    resumed.run(5)

    from torchrl_bies.es.problem import SMDPProblem
    monkeypatch.setattr(SMDPProblem, "merges_theta", property(lambda self: False))
    alone = make(tmp_path / "alone")
    alone.run(5)
    rows, theta = _numbers(alone)
    for loop in (merged, resumed):
        got_rows, got_theta = _numbers(loop)
        assert got_rows == rows and torch.equal(got_theta, theta)
    assert merged.clouds == alone.clouds


def test_an_iteration_evaluated_ahead_does_not_count_the_time_before_its_ask(tmp_path, make_loop):
    """The next population is evaluated by tell(); its iteration's wall time still starts at ask(): the caller's
    time between the two (a logger, a trainer's hooks) is nobody's iteration."""
    import time

    loop = make_loop(tmp_path / "run", hidden=(16,))
    loop.step(4)
    assert loop._ahead is not None
    time.sleep(1.0)
    loop.step(4)
    per_iteration = loop.history[1]["wall_time_s"] - loop.history[0]["wall_time_s"]
    assert 0 < per_iteration < 0.5
