"""One resumable sweep of tasks × methods × seeds: the paper's Tables 2, 3 and 4 (issue #9).

    python examples/sweep.py --preset paper --jobs 2     # Tables 2-4: 15 tasks × 4 methods × 3 seeds
    python examples/sweep.py --preset table2 --jobs 2    # Table 2 only: 12 tasks
    python examples/sweep.py --tasks hopper-medium walker2d-mixed --methods bc bies es_wp --seeds 0 1
    python examples/sweep.py --tasks hopper-medium --methods como_cma_es mopo mbpo --seeds 0   # MOPO: examples/mopo.py
    python examples/results.py sweeps/paper/runs --out sweeps/paper/results --paper-tables --smdp-reports sweeps/paper/smdp

Per (task, seed) it trains one S-MDP with ``examples/train_smdp.py`` (its model-quality report goes
to ``<dir>/smdp/<task>/seed<k>/smdp_report.json``), then runs every method on it with
``examples/bies.py`` (``<dir>/runs/<task>/<method>/seed<k>``; ``mopo`` and ``mbpo`` with ``examples/mopo.py``,
:data:`PROGRAMS`; a method that is neither is refused before anything runs). Whenever a slot is free the first job
in that order whose S-MDP is trained starts (:mod:`torchrl_bies.sweep`), so a finished S-MDP's runs
go before the next S-MDP and the tables fill (task, seed) by (task, seed), not after every S-MDP.
The sweep directory is fixed (``sweeps/<preset>`` or ``--dir``), so running the same command after a
kill skips the finished jobs (their ``summary.json`` / ``smdp_report.json`` exists) and resumes the
unfinished ones from their checkpoints; ``--status`` prints what is finished, unfinished and
pending, and runs nothing. A run and ``--status`` both say how long what is left takes, each job
timed by the finished ones most like it (:func:`torchrl_bies.sweep.time_left`; the sweep's,
``--archive``'s, ``--smdp-reports``'). ``--jobs`` jobs run side by side, each with ``cpus // jobs``
torch threads, and each logs a line per S-MDP epoch or per ~5 % of its run to its ``job.log``. With
``--archive DIR`` each finished run's summary and metrics (not its plots) are also copied to
``DIR/<task>/<method>/seed<k>`` (the layout of ``docs/results_runs``) the moment it finishes, so
that they can be committed one by one while the sweep goes on, and a run already there is not rerun
(nor an S-MDP whose runs all are), so a fresh machine or sweep directory continues from the
committed archive; ``--smdp-reports DIR`` does the same for each trained S-MDP's model-quality
report (``DIR/<task>-seed<k>.json``, the layout of ``docs/smdp``), and ``--smdp-store DIR`` for the
S-MDP itself (``DIR/<name>/ensemble.pt``, the layout of a checkout's ``artifacts/smdp``, and its row in the
store's index ``DIR/README.md``, :func:`torchrl_bies.evaluation.smdp_store_index.list_in_store`, which links its report:
the ``--smdp-reports`` copy, or else one kept beside it as ``DIR/<name>/smdp_report.json``; with the shorter
budgets' S-MDPs its training saved, ``model.snapshots``, beside it); every job searches the store after its
cache: commit it, and a fresh machine with the same library versions, whose regenerated dataset matches bit for
bit, loads the S-MDP instead of training it for an hour). ``--mopo-args`` gives the MOPO/MBPO runs their own overrides
(their budget, ``mopo.epochs=...``), which the other programs would refuse; it does not redo a MOPO run already
finished or archived (delete it there to rerun it at another budget: its summary records the budget it ran).
A method ``<config>_no_bc`` runs ``algo=<config> algo/bc=none``, the name its runs get.
A report already in ``--smdp-reports`` that describes another S-MDP (another machine's), or the same S-MDP's
training when this sweep's job was a cache hit, is kept, not overwritten. Anything after ``--`` is passed
to every job (e.g. ``-- model=tiny +experiment=quick``).
"""
from __future__ import annotations

import argparse
import itertools
import json
import signal
import sys
from pathlib import Path

REPO = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(REPO))

from torchrl_bies.tasks import ENVS, LEVELS  # noqa: E402
from torchrl_bies.checkpoint import atomic_copy  # noqa: E402
from torchrl_bies.data.root import data_root  # noqa: E402
from torchrl_bies.digests import add_to_manifest  # noqa: E402
from torchrl_bies.evaluation.paper import PROJECT_METHODS, SAME_AS  # noqa: E402
from torchrl_bies.evaluation.results import archive_run  # noqa: E402
from torchrl_bies.evaluation.smdp_store_index import list_in_store, listed_in_store  # noqa: E402
from torchrl_bies.models.cache import store_snapshots, stored_ensemble  # noqa: E402
from torchrl_bies.runtime import available_cpus  # noqa: E402
from torchrl_bies.sweep import Job, queue_status, run_queue, time_left  # noqa: E402

ALL_TASKS = [f"{env}-{level}" for level in ("random", "medium", "medium-replay", "medium-expert") for env in
             ("halfcheetah", "hopper", "walker2d")]
PRESETS = {
    # Table 2: 12 tasks; the project's methods (COMO-CMA-ES and MOPO ran on the medium tasks: docs/results.md)
    "table2": (ALL_TASKS, list(PROJECT_METHODS)),
    # Table 3: BiES vs ES w/p on hopper and walker2d, five levels (mixed included)
    "table3": ([f"{env}-{level}" for env in ("hopper", "walker2d")
                for level in ("random", "medium", "medium-replay", "medium-expert", "mixed")], ["bies", "es_wp"]),
    # Table 4: with vs without BC initialisation, 15 tasks
    "table4": ([f"{env}-{level}" for level in ("random", "medium", "medium-replay", "medium-expert", "mixed")
                for env in ("halfcheetah", "hopper", "walker2d")], ["bies", "bies_no_bc"]),
    # all three tables at once: the 15 tasks × the project's methods, in the order of the results protocol
    # (docs/results.md: medium, then the cheapest S-MDPs first)
    "paper": ([f"{env}-{level}" for level in ("medium", "medium-replay", "random", "medium-expert", "mixed")
               for env in ("halfcheetah", "hopper", "walker2d")], list(PROJECT_METHODS)),
}


#: methods run by another program than ``examples/bies.py``: the script and the overrides it gets (the rest of a
#: job's arguments, ``env= data= seed=`` and anything after ``--``, are the same)
PROGRAMS = {"mopo": ("examples/mopo.py", ()), "mbpo": ("examples/mopo.py", ("mopo.penalty=0",))}


def known_methods() -> list[str]:
    """Every method a sweep can run: the ``algo`` configs of ``examples/bies.py`` and :data:`PROGRAMS`; besides
    them, ``<config>_no_bc`` runs a config from a random start (:func:`run_command`)."""
    from torchrl_bies.config import CONFIG_DIR  # noqa: PLC0415

    return sorted({path.stem for path in (CONFIG_DIR / "algo").glob("*.yaml")} | set(PROGRAMS))


def is_method(name: str) -> bool:
    """A name :func:`run_command` can run: a known method, or ``<known algo config>_no_bc``.

    >>> is_method("bies_con_sgd_no_bc"), is_method("bies_no_bc"), is_method("mopo_no_bc"), is_method("nope")
    (True, True, False, False)
    """
    known = known_methods()
    return name in known or (name.endswith("_no_bc") and name.removesuffix("_no_bc") in set(known) - set(PROGRAMS))


def run_command(method: str, env: str, level: str, seed: int, extra: list[str], out: Path,
                mopo_args: list[str] = ()) -> list[str]:
    """The command of one run: ``examples/bies.py algo=<method>``, or the method's own program (:data:`PROGRAMS`);
    ``mopo_args`` (``--mopo-args``) go to the MOPO/MBPO runs only, after the overrides every job gets.

    >>> run_command("mbpo", "hopper", "medium", 1, [], Path("r"), ["mopo.epochs=60"])[1:]
    ['examples/mopo.py', 'env=hopper', 'data=medium', 'mopo.penalty=0', 'seed=1', 'mopo.epochs=60', 'hydra.run.dir=r']
    """
    if method.endswith("_no_bc") and method not in known_methods():  # a config without BC: the name bies.py gives it
        own = (f"algo={method.removesuffix('_no_bc')}", "algo/bc=none")
    else:
        own = (f"algo={method}",)
    script, own = PROGRAMS.get(method, ("examples/bies.py", own))
    return [sys.executable, script, f"env={env}", f"data={level}", *own, f"seed={seed}", *extra,
            *(mopo_args if method in PROGRAMS else ()), f"hydra.run.dir={out}"]


def split_task(task: str) -> tuple[str, str]:
    """``"walker2d-medium-replay"`` -> ``("walker2d", "medium-replay")``, or a one-line error."""
    env, _, level = task.partition("-")
    if env not in ENVS or level not in LEVELS:
        raise SystemExit(f"error: unknown task {task!r}: <env>-<level> with env in {', '.join(ENVS)} and level in "
                         f"{', '.join(LEVELS)}")
    return env, level


def timed_products(sweep: Path, archive: Path | None, smdp_reports: Path | None) -> list[tuple[tuple, float]]:
    """``(key, seconds)`` of every finished S-MDP and run in the sweep directory, ``--archive`` and
    ``--smdp-reports``, keyed as :func:`job_key` (each (task, method, seed) once): the S-MDP's training
    time, a run's data, BC and search time (not its S-MDP's, which the sweep trains as a job of its own),
    all summed over the pieces of a resumed job."""
    found = {}
    sources = [(path, path.parent.parent.name, "S-MDP", path.parent.name)
               for path in sweep.glob("smdp/*/seed*/smdp_report.json")]
    if smdp_reports is not None:
        sources += [(path, path.stem.rpartition("-seed")[0], "S-MDP", "seed" + path.stem.rpartition("-seed")[2])
                    for path in smdp_reports.glob("*-seed*.json")]
    for root in (sweep / "runs", archive):
        if root is not None:
            sources += [(path, path.parent.parent.parent.name, path.parent.parent.name, path.parent.name)
                        for path in root.glob("*/*/seed*/summary.json")]
    for path, task, method, seed in sources:
        env, _, level = task.partition("-")
        if env not in ENVS or level not in LEVELS:
            continue
        try:
            product = json.loads(path.read_text())
        except (OSError, ValueError):  # being written, or not ours: it does not time anything
            continue
        if not isinstance(product, dict):
            continue
        if method == "S-MDP":
            seconds = product.get("train_wall_s")  # summed over resumes by the trainer
        else:  # times["es_s"] is the last piece's only; es_wall_time_s is the search's over every piece
            times = product.get("times") or {}
            search = product.get("es_wall_time_s")
            stages = [times.get("data_s"), times.get("bc_s"), times.get("es_s") if search is None else search]
            seconds = sum(v for v in stages if isinstance(v, (int, float))) or product.get("wall_time_s")  # MOPO
        if isinstance(seconds, (int, float)) and seconds > 0:
            key = job_key(method, env, level)
            found.setdefault((key, seed), (key, float(seconds)))  # a run and its alias's: one
    return list(found.values())


def job_key(method: str, env: str, level: str) -> tuple:
    """How :func:`torchrl_bies.sweep.time_left` matches a job to the finished ones: an S-MDP by its level
    (the dataset's size sets its budget) then env, a run by its method (a name of the same configuration,
    :data:`~torchrl_bies.evaluation.paper.SAME_AS`, as the method), env, level."""
    if method == "S-MDP":
        return "S-MDP", level, env
    return "runs", next((m for m, names in SAME_AS.items() if method in names), method), env, level


def main() -> None:
    argv = sys.argv[1:]
    extra = argv[argv.index("--") + 1:] if "--" in argv else []
    argv = argv[:argv.index("--")] if "--" in argv else argv
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--preset", choices=sorted(PRESETS), default=None)
    parser.add_argument("--tasks", nargs="+", default=None, help="<env>-<level> (default: the preset's)")
    parser.add_argument("--methods", nargs="+", default=None,
                        help="algo configs, <config>_no_bc, mopo, mbpo (default: the preset's)")
    parser.add_argument("--seeds", nargs="+", type=int, default=[0, 1, 2])
    parser.add_argument("--jobs", type=int, default=2, help="jobs side by side (each gets cpus // jobs threads)")
    parser.add_argument("--dir", type=Path, default=None, help="sweep directory (default: sweeps/<preset>)")
    parser.add_argument("--archive", type=Path, default=None,
                        help="copy each finished run's summary and metrics to ARCHIVE/<task>/<method>/seed<k>")
    parser.add_argument("--smdp-reports", type=Path, default=None,
                        help="copy each trained S-MDP's smdp_report.json to SMDP_REPORTS/<task>-seed<k>.json")
    parser.add_argument("--smdp-store", type=Path, default=None,
                        help="copy each trained S-MDP to SMDP_STORE/<name>/ensemble.pt and list it in SMDP_STORE/README.md "
                             "(e.g. artifacts/smdp)")
    parser.add_argument("--mopo-args", nargs="+", default=[], metavar="OVERRIDE",
                        help="overrides for the mopo/mbpo runs only (e.g. mopo.epochs=60: examples/mopo.py's budget; "
                        "what follows -- goes to every job)")
    parser.add_argument("--status", action="store_true",
                        help="print each job's state (finished / archived / unfinished: its log's last line / "
                             "pending) and the time left, and exit")
    args = parser.parse_args(argv)
    if args.preset is None and (args.tasks is None or args.methods is None):
        parser.error("give --preset, or both --tasks and --methods")
    tasks = list(dict.fromkeys(args.tasks or PRESETS[args.preset][0]))  # each once, in the order given
    methods = list(dict.fromkeys(args.methods or PRESETS[args.preset][1]))
    seeds = list(dict.fromkeys(args.seeds))
    if unknown := [m for m in methods if not is_method(m)]:  # before any S-MDP trains for an hour
        parser.error(f"unknown method(s) {', '.join(unknown)}; valid: {', '.join(known_methods())} (and "
                     "<config>_no_bc: a config from a random start)")
    if args.mopo_args and not set(methods) & set(PROGRAMS):
        parser.error(f"--mopo-args without a MOPO method ({', '.join(PROGRAMS)}) would change nothing")
    if args.jobs < 1:
        parser.error(f"--jobs must be ≥ 1, got {args.jobs}")
    sweep = (args.dir or Path("sweeps") / (args.preset or "custom")).resolve()
    threads = max(1, available_cpus() // args.jobs)
    args.archive = args.archive and args.archive.resolve()
    args.smdp_reports = args.smdp_reports and args.smdp_reports.resolve()
    args.smdp_store = args.smdp_store and args.smdp_store.resolve()

    def copy_of(job):  # where --smdp-reports / --archive keeps a copy of the job's product (None: no copy)
        if job.kind == "S-MDP" and args.smdp_reports is not None:
            return args.smdp_reports / f"{job.done.parent.parent.name}-{job.done.parent.name}.json"
        if job.kind == "runs" and args.archive is not None:
            return args.archive / job.done.parent.relative_to(sweep / "runs")
        return None

    def model_of(report: Path) -> str | None:  # the S-MDP a report describes (None: a report from before the key)
        try:
            return json.loads(report.read_text()).get("model")
        except (OSError, ValueError, AttributeError):
            return None

    def trained_here(report: Path) -> bool:  # a report written by the S-MDP's training, not by a cache hit
        try:
            return json.loads(report.read_text()).get("cache_hit") is False
        except (OSError, ValueError, AttributeError):
            return False

    def stored_copy(job):  # where --smdp-store keeps the S-MDP job's ensemble (None: no copy, or no name in its report)
        if job.kind != "S-MDP" or args.smdp_store is None:
            return None
        name = model_of(job.done)
        if name is None:
            print(f"[sweep] S-MDP not stored: {job.done} names no model (it predates the key: delete it and rerun, "
                  "a cache hit takes seconds)", flush=True)
        return None if name is None else args.smdp_store / name / "ensemble.pt"

    def export(job):
        if (copy := copy_of(job)) is not None:
            kept = job.kind == "S-MDP" and copy.is_file()
            if kept and (other := model_of(copy)) != model_of(job.done):
                # another S-MDP's record (another machine's data, say): kept; this one's stays in the sweep
                print(f"[sweep] S-MDP report not copied: {copy} describes another S-MDP ({other}); "
                      f"this one's is {job.done}", flush=True)
            elif kept and trained_here(copy) and not trained_here(job.done):
                # the same S-MDP's training record (its time, its pieces) is not replaced by a later cache hit's
                print(f"[sweep] S-MDP report kept: {copy} is its training's; this sweep's cache hit is {job.done}",
                      flush=True)
            elif job.kind == "S-MDP":
                print(f"[sweep] S-MDP report: {atomic_copy(job.done, copy)}", flush=True)
            else:
                print(f"[sweep] archived: {archive_run(job.done.parent, copy)}", flush=True)
        if (stored := stored_copy(job)) is not None and not stored.is_file():
            trained = stored_ensemble(data_root() / "models" / stored.parent.name / stored.name)
            if trained is None:
                print(f"[sweep] S-MDP not stored: {stored.parent.name} is in no cache or store under {data_root()}",
                      flush=True)
            else:
                print(f"[sweep] S-MDP stored: {atomic_copy(trained, stored)}", flush=True)
                add_to_manifest(args.smdp_store, stored)  # the store's loader accepts only what its manifest lists
        if stored is not None and stored.is_file():  # the shorter budgets' S-MDPs it saved (model.snapshots) beside
            # it, also those a resumed training took before its resume, which its report does not name
            for target in store_snapshots(args.smdp_store, data_root() / "models", of=stored.parent.name):
                print(f"[sweep] S-MDP snapshot stored: {target}", flush=True)
        if stored is not None and stored.is_file():  # its row in the store's index (once; a kill in between: next run)
            report = copy if copy is not None and model_of(copy) == model_of(job.done) else job.done
            if report == job.done:  # no copy of its report to link to: one beside the stored ensemble, in the store
                beside = stored.parent / "smdp_report.json"
                if not beside.is_file():
                    add_to_manifest(args.smdp_store, atomic_copy(job.done, beside))
                report = beside
            checkout = next((p for p in args.smdp_store.parents if (p / ".git").exists()), None)  # the store's
            shown = report.relative_to(checkout) if checkout and report.is_relative_to(checkout) else report
            task, seed = job.done.parent.parent.name, int(job.done.parent.name.removeprefix("seed"))
            if list_in_store(args.smdp_store, json.loads(report.read_text()), task, seed, str(shown)):
                print(f"[sweep] S-MDP listed in {args.smdp_store / 'README.md'}", flush=True)

    def copied(job):
        copy, stored = copy_of(job), stored_copy(job)
        return ((copy is None or (copy / "summary.json" if job.kind == "runs" else copy).is_file())
                and (stored is None or stored.is_file() and listed_in_store(args.smdp_store, stored.parent.name)))

    # Create the jobs: per (task, seed), its S-MDP, then every method on it (the order they start in)
    jobs, keys = [], {}
    for task, seed in itertools.product(tasks, seeds):
        env, level = split_task(task)
        out = sweep / "smdp" / task / f"seed{seed}"
        smdp = Job("S-MDP", [sys.executable, "examples/train_smdp.py", f"env={env}", f"data={level}",
                             f"seed={seed}", *extra, f"hydra.run.dir={out}"], out / "smdp_report.json", out / "job.log")
        jobs.append(smdp)
        keys[smdp.done] = job_key("S-MDP", env, level)
        for algo in methods:
            out = sweep / "runs" / task / algo / f"seed{seed}"
            jobs.append(Job("runs", run_command(algo, env, level, seed, extra, out, args.mopo_args),
                            out / "summary.json", out / "job.log", after=smdp.done))
            keys[jobs[-1].done] = job_key(algo, env, level)
    # A run already in --archive (made by another sweep directory or machine) is not rerun, nor an S-MDP
    # whose runs are all archived or finished: the archive is the record (delete a run's folder there to rerun it)
    def in_archive(job):  # its copy_of, or the same under a name of exactly its configuration (paper.SAME_AS)
        copy = copy_of(job)
        algo = copy.parent.name
        return any((copy.parent.parent / name / copy.name / "summary.json").is_file()
                   for name in (algo, *SAME_AS.get(algo, ())))

    archived = {job.done for job in jobs if job.kind == "runs" and args.archive is not None and not job.finished
                and in_archive(job)}
    archived |= {job.done for job in jobs if job.kind == "S-MDP" and not job.finished and all(
        run.finished or run.done in archived for run in jobs if run.after == job.done)}
    for kind in ("S-MDP", "runs"):
        mine = [job for job in jobs if job.kind == kind]
        print(f"[sweep] {kind}: {len(mine)} jobs, {sum(job.finished for job in mine)} already done"
              + (f", {sum(job.done in archived for job in mine)} "
                 f"{'archived' if kind == 'runs' else 'not needed (its runs done or archived)'}" if archived else ""),
              flush=True)
    left = [job for job in jobs if not job.finished and job.done not in archived]
    if left:
        seconds = time_left([keys[job.done] for job in left], timed_products(sweep, args.archive, args.smdp_reports),
                            args.jobs)
        counts = ", ".join(f"{sum(job.kind == kind for job in left)} {kind}" for kind in ("S-MDP", "runs"))
        took = None if seconds is None else f"{seconds / 3600:.1f} h" if seconds >= 3600 else f"{seconds / 60:.0f} min"
        print(f"[sweep] left: {counts}: " + (f"about {took} at {args.jobs} side by side (each job timed as the median "
              "of the finished ones most like it, a job in flight counted whole)" if took is not None else
              "no finished job of each kind to estimate the time from"), flush=True)
    if args.status:
        per_task = {}
        for job, state in queue_status(jobs):
            if job.done in archived:
                state = "archived" if job.kind == "runs" else "not needed: its runs are done or archived"
            where = job.done.parent.relative_to(sweep)
            print(f"{job.kind:>5}  {where}  {state}")
            if job.kind == "runs":  # the table cells: done (finished or archived) / in the making / not started
                counts = per_task.setdefault(where.parts[1], {"done": 0, "unfinished": 0, "pending": 0})
                counts["done" if state in ("finished", "archived") else state.split(":")[0]] += 1
        print("[sweep] runs per task: " + "; ".join(f"{task} {c['done']}/{sum(c.values())} done" + (
            f", {c['unfinished']} unfinished" if c["unfinished"] else "") for task, c in per_task.items()))
        return

    # Run them: a finished S-MDP's runs go before the next S-MDP; each product is copied out as it appears
    print(f"[sweep] {args.jobs} at a time, {threads} thread(s) each -> {sweep}", flush=True)
    failed = []

    def skipped(job, why):
        failed.append(job.done.parent)
        print(f"[sweep] SKIPPED: {job.done.parent} ({why})", flush=True)

    for job in jobs:  # finished by an earlier call that was killed before it copied the product out
        if job.finished and not copied(job):
            export(job)
    jobs = [job for job in jobs if job.done not in archived and job.after not in archived]  # (those runs are done)
    # a kill of this process (Slurm's SIGTERM, a closed terminal) stops its jobs too: they resume on the next call
    for sig in (signal.SIGTERM, signal.SIGHUP):
        signal.signal(sig, lambda signum, _: sys.exit(128 + signum))
    for job, rc, seconds in run_queue(jobs, args.jobs, threads, cwd=REPO, on_skip=skipped):
        if not job.finished:
            failed.append(job.done.parent)
            print(f"[sweep] FAILED (exit status {rc}, no {job.done.name}): {job.done.parent} (log: {job.log})",
                  flush=True)
            continue
        if rc:
            print(f"[sweep] exit status {rc} but {job.done.name} is written, so it counts as finished "
                  f"(log: {job.log})", flush=True)
        print(f"[sweep] done in {seconds:.0f}s: {job.done.parent}" if seconds else
              f"[sweep] finished meanwhile by another call: {job.done.parent}", flush=True)
        export(job)
    if failed:
        raise SystemExit(f"error: {len(failed)} job(s) failed or skipped; rerun the same command to retry them")
    # the tables of every run: the archive is the record (it holds runs of other sweep directories and machines)
    reports = [d for d in (args.smdp_reports, args.smdp_store) if d is not None] or [sweep / "smdp"]
    print(f"[sweep] complete: python examples/results.py {args.archive or sweep / 'runs'} --out {sweep / 'results'} "
          f"--paper-tables --smdp-reports {' '.join(map(str, reports))}")  # not into docs/: that is the record's


if __name__ == "__main__":
    main()
