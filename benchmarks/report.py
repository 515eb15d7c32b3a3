"""Renders docs/performance.md from the JSON the benchmarks wrote (numbers are never typed).

    python benchmarks/rollout.py && python benchmarks/train.py && python benchmarks/report.py

Studies whose protocol and verdict are prose (a declaration written before its run, then its result) live in
``benchmarks/notes/*.md`` and are included where they belong (:data:`NOTES`); edit them there, not in the output.
"""
from __future__ import annotations

import json
from pathlib import Path

HERE = Path(__file__).parent
OUT = HERE.parent / "docs" / "performance.md"


#: hand-written sections (protocols declared before their runs, with their results), by where they go
NOTES = {"after_train_levers": ["bfloat16.md"]}


def _notes(where: str) -> list[str]:
    return [(HERE / "notes" / name).read_text().rstrip("\n") + "\n" for name in NOTES[where]]


def _load(name):
    path = HERE / "results" / f"{name}.json"
    return json.loads(path.read_text()) if path.is_file() else None


def _table(header: list[str], rows: list[list[str]]) -> list[str]:
    """Markdown table lines; the first column left-aligned, the others right-aligned."""
    return ["| " + " | ".join(header) + " |", "|---|" + "---:|" * (len(header) - 1),
            *("| " + " | ".join(r) + " |" for r in rows)]


def _targets(roll, peer, e2e) -> list[str]:
    """Issue #13's measurable targets next to the latest numbers of the result files."""
    rows = []
    if roll:
        peak = max(roll["bmm_gflops"].values())
        for b, target in (("64", 50), ("512", 70)):
            st = roll["smdp_step"][b]
            alone = st["ensemble_gflops"] / peak
            budget_ms = st["ensemble_mflop"] / (target / 100 * peak)  # the whole step's time at the target
            note = (f"the ensemble forward alone reaches {100 * alone:.0f} %: the target is above it" if alone * 100 < target
                    else f"the ensemble forward alone reaches {100 * alone:.0f} %: at the target the rest of the step "
                         f"(policy, termination, q, u, sampling; {st['ms'] - st['ensemble_ms']:.2f} ms now) may take "
                         f"{max(budget_ms - st['ensemble_ms'], 0):.2f} ms")
            rows.append(f"| S-MDP step at {b} rows, fraction of the bmm peak | ≥ {target} % | "
                        f"{100 * st['fraction_of_peak']:.0f} % | {note} |")
    if peer:
        ratios = ", ".join(f"{r['ratio']:.2f}×" for r in peer["rows"].values())
        floors = ", ".join(f"{r['peer_over_floor']:.2f}×" for r in peer["rows"].values())
        rows.append(f"| OfflineRL-Kit / ours, {' / '.join(peer['rows'])} rows | ≥ 2.5× | {ratios} | OfflineRL-Kit / "
                    f"the shared floor (the ensemble's matmuls alone): {floors}: out of reach in float32 |")
    if e2e:
        fresh = [r for r in e2e if "loadavg_1min" in r and r["smdp_cache_hit"]]
        cold = [r for r in e2e if not r["smdp_cache_hit"]]
        if fresh:
            rows.append(f"| README main job, fresh machine (2 cores) | < 20 min | {fresh[-1]['wall_s'] / 60:.1f} min | "
                        f"loads the shipped S-MDP; ES {fresh[-1]['stages_s']['es_s']:.0f} s of it |")
        if cold:  # the first cold record is the 40-epoch recipe of that issue's time
            rows.append(f"| S-MDP trained cold (40 epochs, 1M rows) | main job < 20 min | "
                        f"{cold[0]['stages_s']['smdp_s'] / 60:.0f} min of S-MDP | shorter trainings miss the holdout "
                        f"MSE (`docs/smdp_budget.md`) |")
    if not rows:
        return []
    return ["## Targets of issue #13", "", "| target | asked | measured | note |", "|---|---|---|---|", *rows, ""]


def _score(x) -> str:
    """A run's normalised score with one decimal; ``–`` where the run has none (a diverged run's final score)."""
    return "–" if x is None else f"{x:.1f}"


def _targets_45(train, peer, levers=None, stage=None, prof=None, mkl=None, prof_t=None, e2e=None) -> list[str]:
    """Issue #45's targets on the training step, the rollout step and the ES stage, old and new side by side
    (one run each)."""
    rows = []
    cells = (levers or {}).get("cells", {})
    old, new, floor = (cells.get(k) for k in ("default (batch 256)", "fused step (batch 256)",
                                              "matmuls alone (batch 256)"))
    if old and new and "fraction_of_peak" in new:  # train_levers.py: both steps and their matmuls in one run
        rows.append(f"| S-MDP training step at batch 256, fraction of the bmm peak (`benchmarks/train_levers.py`, "
                    f"{levers['machine']}, torch threads {levers['threads']}) | ≥ 70 % | "
                    f"{100 * old['fraction_of_peak']:.0f} % → {100 * new['fraction_of_peak']:.0f} % | `step: autograd` "
                    f"{old['ms_per_step']:.2f} ms → `step: fused` {new['ms_per_step']:.2f} ms "
                    f"({new['ms_per_step'] / old['ms_per_step']:.2f}×); its 14 matmuls alone "
                    + (f"{floor['ms_per_step']:.2f} ms ({100 * floor['fraction_of_peak']:.0f} % of the peak), so the "
                       f"rest of the fused step costs {new['ms_per_step'] - floor['ms_per_step']:.2f} ms" if floor
                       else "not measured")
                    + (f"; the matmuls, SiLU passes and Adam alone cap it at "
                       f"{100 * prof_t['fraction_of_peak']['eager_floor']:.0f} %, leaving "
                       f"{prof_t['rest']['allowed_at_70_ms']:.2f} ms at 70 % for the rest, which takes "
                       f"{prof_t['rest']['measured_ms']:.2f} ms (`benchmarks/train_profile.py`, the step "
                       f"{prof_t['fraction_of_peak']['step'] * 100:.0f} % there)" if prof_t else "")
                    + ". `matmul_dtype: bfloat16` (opt-in, another model): the bfloat16 section below |")
    elif train and train.get("train_step_fused"):
        old, new = train["train_step"]["256"], train["train_step_fused"]["256"]
        rows.append(f"| S-MDP training step at batch 256, fraction of the bmm peak (torch threads {train['threads']}) "
                    f"| ≥ 70 % | {100 * old['fraction_of_peak']:.0f} % → {100 * new['fraction_of_peak']:.0f} % "
                    f"| `step: autograd` {old['ms_per_step']:.2f} ms → `step: fused` {new['ms_per_step']:.2f} ms "
                    f"({new['ms_per_step'] / old['ms_per_step']:.2f}×) |")
    if mkl and "fused step" in mkl["workloads"]:
        w = mkl["workloads"]["fused step"]
        rows.append(f"| S-MDP training step at batch 256 on an AMD CPU, MKL's Intel path against its own "
                    f"(`benchmarks/mkl_dispatch.py`, {mkl['machines']['off']}, torch threads {mkl['threads']}) | – | "
                    f"{w['off_ms']:.2f} → {w['auto_ms']:.2f} ms ({w['ratio']:.2f}×) | the default from this version "
                    "on (`torchrl_bies.mkl_dispatch`); the fractions of the peak above are "
                    + ("the Intel path's" if train and "MKL Intel path" in train.get("machine", "") else
                       "MKL's own path's") + ", step and peak alike; the MKL section below |")
    if peer and any("floor_noalloc_ms" in v for v in peer["rows"].values()):
        for k, v in peer["rows"].items():
            if k in ("512", "4096") and "floor_noalloc_ms" in v:
                rows.append(f"| ours / floor at {k} rows (`benchmarks/peer.py`) | ≤ 1.15× | "
                            f"{v['allocating_over_floor']:.2f}× → {v['ours_over_floor']:.2f}× | the floor without "
                            f"allocation: {v['ours_over_floor_noalloc']:.2f}×; OfflineRL-Kit / ours "
                            f"{v['ratio']:.2f}× |")
    if stage:
        sp = stage["s_per_iteration"]
        rows.append(f"| ES stage at 2 threads / today's code (`benchmarks/es_stage.py`, {stage['machine']}) | ≤ 0.55× | "
                    f"{sp['baseline@2']:.2f} → {sp['this@2']:.2f} s/it ({sp['this@2'] / sp['baseline@2']:.2f}×) | "
                    f"at 1 thread {sp['baseline@1']:.2f} → {sp['this@1']:.2f} s/it; metrics.csv the same at 1 and 2 "
                    f"threads: baseline {stage['same_metrics_at_every_thread_count']['baseline']}, this "
                    f"{stage['same_metrics_at_every_thread_count']['this']}"
                    + (f"; matmuls are {100 * prof['matmul_share']:.0f} % of a population evaluation, so even with the rest free "
                       f"and perfect scaling 2 threads need {prof['matmul_share'] * sp['this@1'] / 2:.2f} s/it "
                       "(`benchmarks/es_profile.py`)" if prof else "") + " |")
    cold = [r for r in e2e or [] if not r["smdp_cache_hit"] and r.get("machine")]  # records since S20 name the machine
    if cold:
        r = cold[-1]
        st = r["stages_s"]
        rows.append(f"| cold main job, no shipped S-MDP (`benchmarks/end_to_end.py`, `TORCHRL_BIES_MODEL_STORE=none`, "
                    f"a fresh data root, {r['machine']}, torch threads {r.get('run_threads')}) | ≤ 25 min | "
                    f"{r['wall_s'] / 60:.1f} min | data {st['data_s']:.0f} s, S-MDP {st['smdp_s']:.0f} s, BC "
                    f"{st['bc_s']:.0f} s, ES {st['es_s']:.0f} s; final {_score(r['final_score'])} from BC "
                    f"{_score(r['bc_score'])}; "
                    f"load average {r['loadavg_1min'][0]:.1f} → {r['loadavg_1min'][1]:.1f} ({r.get('label', '')}) |")
    if not rows:
        return []
    return ["## Targets of issue #45", "", "| target | asked | before → after | note |", "|---|---|---|---|",
            *rows, ""]


def _es_profile(prof, stage) -> list[str]:
    """Where one ES iteration's time goes, and the bound its matmul share sets on the 2-thread target."""
    if not prof:
        return []
    share = prof["matmul_share"]
    lines = ["### Where one ES iteration's time goes (`benchmarks/es_profile.py`)", "",
             f"{prof['machine']}, {prof['cpus']} CPUs, torch threads {prof['threads']}, load average "
             f"{prof['loadavg_1min'][0]:.1f} → {prof['loadavg_1min'][1]:.1f}, {prof['date']}: one population "
             f"evaluation of the main job's ES stage (its behaviour clone's population) took {prof['evaluate_s']:.2f} s "
             f"unprofiled; under the profiler, the batched matmuls (the ensemble's and the policy's layers) are "
             f"**{100 * share:.1f} %** of the self CPU time.", "",
             *_table(["op", "share of self time", "calls"],
                     [[f"`{r['op']}`", f"{100 * r['share']:.1f} %", str(r["calls"])] for r in prof["top"]]), ""]
    if stage:
        sp = stage["s_per_iteration"]
        bound, target = share * sp["this@1"] / 2, 0.55 * sp["baseline@2"]
        lines += [f"With every other op free and the matmuls sped up 2× on 2 threads, an iteration would take "
                  f"{share:.3f} × {sp['this@1']:.2f} s / 2 = **{bound:.2f} s** (this checkout's 1-thread time from "
                  f"`benchmarks/es_stage.py`); issue #45's target is 0.55 × the baseline's {sp['baseline@2']:.2f} s = "
                  f"**{target:.2f} s**, {100 * (target / bound - 1):+.0f} % from that bound. "
                  + ("So in float32, with the ensemble's FLOPs as they are (every member is needed for q), no split of "
                     "the work across the two cores reaches the target." if target < bound else
                     "So the target needs every op but the matmuls nearly free and the matmuls scaling perfectly: in "
                     "float32, with the ensemble's FLOPs as they are (every member is needed for q), a split of the work "
                     "across the two cores alone cannot get there." if target < 1.1 * bound else
                     f"The bound leaves the rest of the iteration room; measured at 2 threads: {sp['this@2']:.2f} s "
                     f"({sp['this@2'] / sp['baseline@2']:.2f}× the baseline).") + " (The share is one population evaluation's, "
                  "measured under the load stated; the 1-thread time is `benchmarks/es_stage.py`'s whole iteration.)",
                  ""]
    return lines


def _train_profile(res) -> list[str]:
    """What bounds the fused training step below 70 % of the bmm peak (``benchmarks/train_profile.py``)."""
    if not res:
        return []
    ms, frac, sh = res["ms"], res["fraction_of_peak"], res["profile_shares"]
    load = res["loadavg_1min"]
    rows = [["step (gather, forward, loss, gradients, Adam)", f"{ms['step']:.2f}", f"{100 * frac['step']:.0f} %"],
            ["gradients (the step without Adam)", f"{ms['gradients']:.2f}", "–"],
            ["Adam alone (its state in the caches)", f"{ms['adam']:.2f}", "–"],
            *([["Adam alone, its state evicted from the caches first", f"{ms['adam, caches evicted']:.2f}", "–"]]
              if "adam, caches evicted" in ms else []),
            ["Adam in the step (step − gradients)", f"{res['adam_in_step_ms']:.2f}", "–"],
            ["Adam's memory floor (7 × 4 bytes per parameter at the stream rate)", f"{res['adam_floor_ms']:.2f}", "–"],
            ["the 14 matmuls alone", f"{ms['matmuls alone']:.2f}", f"{100 * frac['matmuls_alone']:.0f} %"],
            ["the SiLU passes (3 forward, 3 backward)", f"{ms['SiLU passes']:.2f}", "–"]]
    bound_rows = [["the matmuls alone", f"{100 * frac['matmuls_alone']:.0f} %"],
                  ["the matmuls and Adam at its memory floor", f"{100 * frac['matmuls_and_adam_floor']:.0f} %"],
                  ["the matmuls at the peak and Adam at its memory floor",
                   f"{100 * frac['peak_matmuls_and_adam_floor']:.0f} %"],
                  ["the eager kernels no step of this model leaves out: the matmuls, the SiLU passes, Adam at its "
                   "best (alone)", f"**{100 * frac['eager_floor']:.0f} %**"],
                  ["the same, Adam as it runs in the step", f"{100 * frac['eager_floor_adam_in_step']:.0f} %"]]
    rest = res["rest"]
    bound_ms = rest["measured_ms"] + rest["adam_cache_misses_ms"] + res["ms"]["SiLU passes"]
    verdict = (f"At 70 % of the peak the step takes {rest['target_ms']:.2f} ms; it takes {res['ms']['step']:.2f} ms. The "
               f"matmuls, the SiLU passes and Adam at its best take {rest['target_ms'] - rest['allowed_at_70_ms']:.2f} ms, "
               + (f"which leaves {rest['allowed_at_70_ms']:.2f} ms for everything else (the gather, the loss and its "
                  f"log-variance bounds, their gradients, the bias rows' decay); that takes {rest['measured_ms']:.2f} ms, "
                  f"and Adam and the gradient pass cost {rest['adam_cache_misses_ms']:.2f} ms more together than apart"
                  + (f" (Adam alone with its state evicted from the caches loses "
                     f"{res['ms']['adam, caches evicted'] - res['ms']['adam']:.2f} ms: each pass evicts what the other "
                     "reads)" if "adam, caches evicted" in res["ms"] else "")
                  + ". Reaching 70 % means removing that interference (Adam on each block while the block is in the "
                  "caches) and cutting the rest by "
                  f"{max(rest['measured_ms'] - rest['allowed_at_70_ms'], 0):.2f} ms (fewer elementwise passes, or "
                  "elementwise work fused into the matmuls); neither is built"
                  if rest["allowed_at_70_ms"] > 0 else
                  "more than the whole budget, so no step built from these eager kernels reaches 70 %")
               + f". The matmuls themselves run at {100 * frac['matmuls_alone']:.0f} % of the peak: what bounds the step is "
               f"the memory-bound work around them, {bound_ms:.1f} ms of SiLU passes, other elementwise work and the "
               "passes' interference")
    return ["### What bounds the training step (`benchmarks/train_profile.py`)", "",
            f"{res['machine']}, {res['cpus']} CPUs, torch threads {res['threads']}, load average {load[0]:.1f} → "
            f"{load[1]:.1f}" + (f" ({res['load']})" if res.get("load") else "") + f", {res['date']}; the fused step "
            f"(`step: fused`, fused Adam) of a fresh hopper-sized ensemble ({res['params']:,} parameters) at batch "
            f"{res['batch']}; bmm peak {res['bmm_peak_gflops']:.0f} GFLOP/s, stream (add) {res['stream_gb_per_s']:.0f} "
            f"GB/s; cells alternating, median of {res['rounds']} rounds × {res['steps']} calls.", "",
            *_table(["part", "ms", "fraction of the bmm peak"], rows), "",
            "The step's fraction of the peak if everything but these parts cost nothing:", "",
            *_table(["bound", "fraction of the bmm peak"], bound_rows), "",
            f"Under the profiler (20 steps, self CPU time) the matmuls are {100 * sh['matmuls']:.0f} %, Adam "
            f"{100 * sh['adam']:.0f} % and everything else {100 * sh['rest']:.0f} %. {verdict}.", ""]


def _mkl_dispatch(res) -> list[str]:
    """MKL's Intel path on an AMD CPU against its own choice (``benchmarks/mkl_dispatch.py``)."""
    if not res:
        return []
    rows = [[name, f"{w['off_ms']:.2f}", f"{w['auto_ms']:.2f}", f"{w['ratio']:.2f}×"]
            for name, w in res["workloads"].items()]
    return ["## MKL's Intel path on an AMD CPU (`benchmarks/mkl_dispatch.py`)", "",
            f"{res['machines']['auto']} against {res['machines']['off']} (`TORCHRL_BIES_MKL_DISPATCH=off`), "
            f"{res['cpus']} CPUs, torch threads {res['threads']}, load average {res['loadavg_1min'][0]:.1f} → "
            f"{res['loadavg_1min'][1]:.1f}, {res['date']}; each cell its own process, the two alternating, "
            f"{res['rounds']} rounds × {res['steps']} repetitions; median of the per-round medians [ms]. The step "
            "is the S-MDP training step of a 7 × 4×200 hopper-sized ensemble at batch 256; `bmm` one of its "
            "layers' batched matmuls, `[7, 256, 201] × [7, 201, 200]`.", "",
            *_table(["workload", "MKL's own [ms]", "Intel path [ms]", "Intel path / own"], rows), ""]


def _eval_share(share, stage) -> list[str]:
    """What the real-env evaluations between iterations cost the ES stage (``benchmarks/eval_share.py``)."""
    if not share or not share["tasks"]:
        return []
    tasks = share["tasks"]
    rows = [[task, str(t["runs"]), f"{t['eval_every']:g}", f"{t['eval_s']:.2f}", f"{t['iteration_s']:.2f}", f"{100 * t['share']:.1f} %",
             ", ".join(t["machines"]), ", ".join(t["threads"])] for task, t in tasks.items()]
    worst = max(t["share"] for t in tasks.values())
    lines = ["### The real-env evaluations between iterations (`benchmarks/eval_share.py`)", "",
             f"Read from the archived runs `{share['runs_glob']}`: the median iteration with a real-env evaluation minus the median one without, and that time's share of "
             "the ES stage.", "",
             *_table(["task", "runs", "evaluated every", "evaluation [s]", "iteration [s]", "share of the stage", "machine", "threads"],
                     rows), ""]
    text = (f"Overlapping the evaluation with the next iterations (issue #45, item 1) could save at most its own "
            f"time: {100 * worst:.1f} % of the stage at most")
    if stage and {"this@1", "this@2"} <= set(stage["s_per_iteration"]):
        sp = stage["s_per_iteration"]
        speed = sp["this@2"] / sp["this@1"]
        at2 = max(t["eval_s"] / (t["eval_every"] * t["iteration_s"] * speed + t["eval_s"]) for t in tasks.values())
        text += (f" at one thread, and about {100 * at2:.1f} % at two, where the population's iterations are "
                 f"{speed:.2f}× as long (`benchmarks/es_stage.py`) and an overlapped evaluation would take one of "
                 "the two cores from them")
    lines += [text + ". It is not built: the saving is inside the machine's run-to-run noise, and it would add "
              "a second process to every run's resume path.", ""]
    return lines


def main() -> None:
    lines = ["# Performance", "", "Produced by `python benchmarks/report.py` from `benchmarks/results/*.json` "
             "(do not edit by hand). Medians over repeats; the machine is shared, so compare ratios measured "
             "in one run.", ""]
    roll, peer, e2e = _load("rollout"), _load("peer"), _load("end_to_end")
    lines += _targets(roll, peer, e2e)
    lines += _targets_45(_load("train"), peer, _load("train_levers"), _load("es_stage"), _load("es_profile"),
                         _load("mkl_dispatch"), _load("train_profile"), e2e)
    if roll:
        peak = max(roll["bmm_gflops"].values())
        lines += ["## S-MDP rollout (`benchmarks/rollout.py`)", "",
                  f"Machine: {roll['machine']}, {roll['cpus']} CPUs, torch threads {roll['threads']}, "
                  f"device {roll['device']}, torch {roll['torch']}.", "",
                  "bmm peak at `[7, B, 200] x [7, 200, 200]`: " +
                  ", ".join(f"B={k}: {v:.1f} GFLOP/s" for k, v in roll["bmm_gflops"].items()) +
                  f" (peak {peak:.1f}).", "",
                  "S-MDP step = policy population + ensemble (in 512-row blocks) + termination + q + u; on the "
                  "right the ensemble forward alone in one block (no 512-row blocking, hence slower at 4096 rows).", "",
                  "| rows | S-MDP step rows/s | GFLOP/s | fraction of peak | ms/step | ensemble: ms | MFLOP | GFLOP/s |",
                  "|---:|---:|---:|---:|---:|---:|---:|---:|"]
        for rows, s in roll["smdp_step"].items():
            lines.append(f"| {rows} | {s['rows_per_s']:,.0f} | {s['gflops']:.1f} | {100 * s['fraction_of_peak']:.0f} % "
                         f"| {s['ms']:.2f} | {s['ensemble_ms']:.2f} | {s['ensemble_mflop']:.0f} | "
                         f"{s['ensemble_gflops']:.1f} |")
        lines += ["", "BiES iteration (64 candidates x 4 start states), first run of the compiled path excluded:", ""]
        lines += _table(["horizon", "fused", "`SMDPEnv.rollout`", "env / fused", "fused + `torch.compile`",
                         "compiled / fused"],
                        [[h, f"{it['fused_s']:.2f} s", f"{it['env_s']:.2f} s", f"{it['env_over_fused']:.2f}",
                          f"{it['compiled_s']:.2f} s", f"{it['compiled_over_fused']:.2f}"]
                         for h, it in roll["bies_iteration"].items()])
        if roll.get("compaction"):
            lines += ["", "BiES iteration on the trained hopper-medium S-MDP (64 candidates x 4 starts, H = 1000), "
                      "where rows terminate: the ensemble on every row until all have fallen vs only on the rows "
                      "still alive (`SMDPProblem(compact=True)`, the default):", ""]
            lines += _table(["policy", "mean rollout length", "all rows", "live rows", "live / all"],
                            [[label, f"{c['mean_length']:.0f}", f"{c['full_s']:.2f} s", f"{c['compact_s']:.2f} s",
                              f"{c['compact_over_full']:.2f}"] for label, c in roll["compaction"].items()])
        lines.append("")
    train = _load("train")
    if train:
        peak = max(train["bmm_gflops"].values())
        lines += ["## Ensemble training (`benchmarks/train.py`)", "",
                  f"Machine: {train['machine']}, {train['cpus']} CPUs, torch threads {train['threads']}, "
                  f"device {train['device']}; bmm peak {peak:.1f} GFLOP/s.", ""]
        if train.get("train_step_fused"):
            lines += ["Both training steps of `fit_ensemble` (`model.train.step`), timed alternately in one run"
                      + (f" ({train['label']}; " if train.get("label") else " (")
                      + f"load average {train.get('loadavg', float('nan')):.1f}): `autograd` (the original, "
                      "PyTorch's default Adam) and `fused` (hand-written gradients, fused Adam).", ""]
            lines += _table(["batch", "autograd ms/step", "fused ms/step", "fused / autograd", "autograd of peak",
                             "fused of peak", "fused: epoch on 1M rows"],
                            [[b, f"{r['ms_per_step']:.2f}", f"{f['ms_per_step']:.2f}",
                              f"{f['ms_per_step'] / r['ms_per_step']:.2f}", f"{100 * r['fraction_of_peak']:.0f} %",
                              f"{100 * f['fraction_of_peak']:.0f} %", f"{f['epoch_s_1M']:.0f} s"]
                             for (b, r), f in zip(train["train_step"].items(), train["train_step_fused"].values())])
        else:
            lines += _table(["batch", "samples/s (rows x members)", "GFLOP/s", "fraction of peak", "epoch on 1M rows"],
                            [[b, f"{r['samples_per_s']:,.0f}", f"{r['gflops']:.1f}",
                              f"{100 * r['fraction_of_peak']:.0f} %", f"{r['epoch_s_1M']:.0f} s"]
                             for b, r in train["train_step"].items()])
        if train.get("trained"):
            lines += ["", "The table above uses a fresh ensemble. Continuing the trained hopper-medium S-MDP "
                      "(batch 256), whose weights include denormal floats:", ""]
            lines += _table(["setting", "ms per step", "epoch on 1M rows"],
                            [[label, f"{ms:.1f}", f"{train.get('train_rows_1M', 800_000) / 256 * ms / 1e3:.0f} s"]
                             for label, ms in train["trained"].items()])
        for key in ("fit_ensemble_epoch", "fit_ensemble_epoch_fused"):
            fe = train.get(key)
            if fe:
                lines += ["", f"One epoch of `fit_ensemble` itself (`step: {fe.get('step', 'autograd')}`; the whole "
                          f"loop: shuffling, gathers from the full tensor, progress bar, holdout evaluation) on "
                          f"{fe['rows']:,} synthetic rows: {fe['ms_per_batch']:.1f} ms per batch-256 step, "
                          f"**{fe['epoch_s_1M']:.0f} s per epoch on 1M transitions**."]
        lines.append("")
    levers = _load("train_levers")
    if levers:
        lines += ["### Levers on the training step (`benchmarks/train_levers.py`)", "",
                  f"{levers['machine']}, {levers['cpus']} CPUs, torch threads {levers['threads']}, load average "
                  f"{levers['loadavg']:.1f}; a fresh hopper-sized ensemble per cell, cells alternating, median over "
                  f"{levers['rounds']} rounds of the per-round median of {levers['steps']} steps.", "",
                  "| lever | ms per step | × default | µs per sample (rows × members) | × default | CPU ms "
                  "| × default |",
                  "|---|---:|---:|---:|---:|---:|---:|"]
        for name, c in levers["cells"].items():
            per_sample = (f"{c['us_per_sample']:.2f} | {c['sample_ratio']:.2f}" if "us_per_sample" in c
                          else "— | —")
            cpu = (f"{c['cpu_ms_per_step']:.2f} | {c['cpu_step_ratio']:.2f}" if "cpu_ms_per_step" in c else "— | —")
            lines.append(f"| {name} | {c['ms_per_step']:.2f} | {c['step_ratio']:.2f} | {per_sample} | {cpu} |")
        lines += ["", "The holdout evaluation runs once per epoch (~3,900 default steps on 1M rows): a negligible "
                  "share. What the levers buy, at most ~1.5× per sample, cannot turn the 40-epoch budget into the "
                  "issue's target by itself; shorter trainings are a model change: `docs/smdp_budget.md`.", ""]
    lines += _train_profile(_load("train_profile"))
    lines += _notes("after_train_levers")
    if e2e:
        lines += ["## End to end (`benchmarks/end_to_end.py`)", "",
                  "A fresh data root (`TORCHRL_BIES_DATA` set to an empty folder) is a cold run: the dataset is "
                  "generated, and the S-MDP trained unless a model store has it — a source checkout ships the "
                  "medium tasks' S-MDPs (`artifacts/smdp`), so the README's main job on a fresh machine loads "
                  "its S-MDP (`S-MDP cached` True); `TORCHRL_BIES_MODEL_STORE=none` trains it. Peak RSS is "
                  "the largest process of the run.", "",
                  "The `algo` column is the method the command ran; a record without it predates the α study, when "
                  "the default `algo=bies` was the literal reading (now `algo=bies_paper`, whose rollouts collapse to "
                  "~20 steps, hence its short ES stage): rerun `benchmarks/end_to_end.py` to time today's default.",
                  "A record with a load average (1-min, before → after the run) is newer; one with a label says "
                  "which side of a change it is.",
                  "", "| label | command | algo | data root | threads | load | S-MDP cached | data | S-MDP | BC | ES | "
                  "total | peak RSS | final score |", "|---|---|---|---|---:|---|---|---:|---:|---:|---:|---:|---:|---:|"]
        for r in e2e:
            st = r["stages_s"]
            algo = r.get("algo", "bies_paper (then the default)")
            load = "{:.1f} → {:.1f}".format(*r["loadavg_1min"]) if "loadavg_1min" in r else "?"
            lines.append(f"| {r.get('label', '')} | `{r['command']}` | {algo} | {r.get('data_root', 'default')} | "
                         f"{r.get('threads', 'default')} | {load} | "
                         f"{r['smdp_cache_hit']} | {st['data_s']:.0f} s | {st['smdp_s']:.0f} s | "
                         f"{st['bc_s']:.0f} s | {st['es_s']:.0f} s | {r['wall_s']:.0f} s | {r['peak_rss_mb']:.0f} MB | "
                         f"{_score(r['final_score'])} |")
        lines.append("")
    if peer:
        lines += ["## Side by side with OfflineRL-Kit (`benchmarks/peer.py`)", "",
                  f"Machine: {peer['machine']}, {peer['cpus']} CPUs, torch threads {peer['threads']}, torch "
                  f"{peer['torch']}; load average {peer['loadavg']:.1f}"
                  + (f" ({peer['load']})" if peer.get("load") else "") + f"; median of {peer['repeats']} × "
                  f"{peer['steps']} steps, ours and theirs alternating.", "",
                  "One S-MDP step at hopper's sizes: a 2×64 policy, then the 7 × 4×200 ensemble with a random "
                  "elite's sample, MOPO's penalty and hopper's termination. OfflineRL-Kit: "
                  "`EnsembleDynamics.step` (NumPy in and out, as its MOPO rollouts run); ours: "
                  "`SMDPWorldModel` on tensors (q included).", "",
                  "The shared floor is the work both sides must do: the ensemble's five batched matmuls, bias adds "
                  "and SiLUs alone. OfflineRL-Kit / floor is the largest ratio any implementation of our step could "
                  "reach at that size on this machine." if any("floor_ms" in v for v in peer["rows"].values()) else "",
                  "",
                  *_table(["rows", "ours [ms]", "OfflineRL-Kit [ms]", "OfflineRL-Kit / ours", "shared floor [ms]",
                           "OfflineRL-Kit / floor", "ours / floor", "ours, allocating / floor",
                           "ours / floor without allocation"],
                          [[k, f"{v['ours_ms']:.2f}", f"{v['peer_ms']:.2f}", f"{v['ratio']:.2f}×",
                            f"{v['floor_ms']:.2f}" if "floor_ms" in v else "–",
                            f"{v['peer_over_floor']:.2f}×" if "peer_over_floor" in v else "–",
                            f"{v['ours_ms'] / v['floor_ms']:.2f}×" if "floor_ms" in v else "–",
                            f"{v['allocating_over_floor']:.2f}×" if "allocating_over_floor" in v else "–",
                            f"{v['ours_over_floor_noalloc']:.2f}×" if "ours_over_floor_noalloc" in v else "–"]
                           for k, v in peer["rows"].items()]), "",
                  "ours, allocating: our step before the world model kept its buffers between steps (the same "
                  "bits); the floor without allocation: the shared floor writing into buffers allocated once "
                  "(see `benchmarks/peer.py`)." if any("allocating_ms" in v for v in peer["rows"].values()) else "",
                  ""]
        bounds = [v["peer_over_floor"] for v in peer["rows"].values() if "peer_over_floor" in v]
        if bounds:
            lines += [f"OfflineRL-Kit / floor is {min(bounds):.2f}–{max(bounds):.2f}× here: a ratio of 2.5× "
                      + ("is out of reach at every size for any step that computes the same ensemble in float32 "
                         "on this machine; what is left to gain is our overhead above the floor (ours / floor)."
                         if max(bounds) < 2.5 else "is within reach where the bound exceeds it."), ""]
    waits = [w for w in (_load("wait_policy"), _load("wait_policy_load1")) if w]
    if waits:
        lines += ["## OpenMP wait policy (`benchmarks/wait_policy.py`)", "",
                  "One batch-256 training step of the 7 × 4×200 ensemble, each (threads, `OMP_WAIT_POLICY`) cell in "
                  "its own process, cells alternating; median over rounds of per-round medians [ms].", ""]
        for w in waits:
            by = {(c["threads"], c["policy"]): c["ms"] for c in w["cells"]}
            lines += [f"{w['machine']}, {w['cpus']} CPUs, {w['load']} busy single-thread process(es) beside it, "
                      f"load average {w['loadavg']:.1f}, {w['rounds']} rounds × {w['repeats']} steps:", "",
                      *_table(["torch threads", "default [ms]", "PASSIVE [ms]", "PASSIVE / default"],
                              [[str(t), f"{by[(t, 'default')]:.1f}", f"{by[(t, 'PASSIVE')]:.1f}",
                                f"{by[(t, 'PASSIVE')] / by[(t, 'default')]:.2f}"]
                               for t in sorted({c["threads"] for c in w["cells"]})]), ""]
    stage = _load("es_stage")
    if stage:
        by = stage["s_per_iteration"]
        threads = sorted({int(k.split("@")[1]) for k in by})
        same = stage["same_metrics_at_every_thread_count"]
        lines += ["## The main job's ES stage (`benchmarks/es_stage.py`)", "",
                  f"{stage['machine']}, {stage['cpus']} CPUs, load average {stage['loadavg_1min'][0]:.1f} → "
                  f"{stage['loadavg_1min'][1]:.1f}, {stage['date']}; hopper-medium, the main job's ES stage from its "
                  f"behaviour clone, {stage['iterations']} iterations × {stage['rounds']} rounds per cell, cells "
                  f"alternating; median seconds per iteration. Baseline: commit `{stage['baseline']}` (torch's "
                  f"intra-op threads, rows not tiled); this checkout: `parallel={stage.get('parallel', 'blocks')}`"
                  " (`blocks`: the population in one block per thread, one torch thread each; `intra_op`: one "
                  "block on torch's intra-op threads, rows in whole tiles).",
                  "", *_table(["threads", "baseline [s/it]", "this [s/it]", "this / baseline"],
                              [[str(t), f"{by[f'baseline@{t}']:.2f}", f"{by[f'this@{t}']:.2f}",
                                f"{by[f'this@{t}'] / by[f'baseline@{t}']:.2f}"] for t in threads]), "",
                  f"metrics.csv the same at every thread count: baseline {same['baseline']}, this {same['this']}. "
                  + (f"At {threads[-1]} threads against 1: baseline {by[f'baseline@{threads[-1]}'] / by['baseline@1']:.2f}×, "
                     f"this {by[f'this@{threads[-1]}'] / by['this@1']:.2f}×. " if len(threads) > 1 and 1 in threads else "")
                  + "", ""]
    lines += _es_stage_changes(sorted((HERE / "results").glob("es_stage_*.json")))
    lines += _es_profile(_load("es_profile"), stage)
    lines += _eval_share(_load("eval_share"), stage)
    lines += _mkl_dispatch(_load("mkl_dispatch"))
    OUT.parent.mkdir(parents=True, exist_ok=True)
    OUT.write_text("\n".join(lines))
    print("\n".join(lines))


def _es_stage_changes(paths) -> list[str]:
    """One row per further ``benchmarks/es_stage.py`` run (``results/es_stage_<name>.json``, each ``--out``): this
    checkout against a recent commit, which isolates one change; each row's own machine, load and date."""
    rows = []
    for path in paths:
        r = json.loads(path.read_text())
        for key, value in sorted(r["s_per_iteration"].items()):
            if key.startswith("this@"):
                t = key.split("@")[1]
                base = r["s_per_iteration"][f"baseline@{t}"]
                rows.append([f"`{path.stem}`", f"`{r['baseline']}`", " ".join(r.get("overrides") or []) or "–", t,
                             f"{base:.2f}", f"{value:.2f}", f"{value / base:.2f}",
                             f"{r['loadavg_1min'][0]:.1f} → {r['loadavg_1min'][1]:.1f}", f"{r['machine']}, {r['date']}"])
    if not rows:
        return []
    return ["### One change at a time", "",
            "The same benchmark against a later baseline commit, so a row measures only what changed since it "
            "(`--out benchmarks/results/es_stage_<name>.json`); median seconds per iteration.", "",
            *_table(["result", "baseline", "overrides", "threads", "baseline [s/it]", "this [s/it]", "this / baseline",
                     "load average", "machine, date"], rows), ""]


if __name__ == "__main__":
    main()
