#!/usr/bin/env python3
"""quadtune's optimisers against Optuna, pycma and Nevergrad at equal budgets.

Every method searches the same box from the same start: the objective's unit
box and its start point as `quadtune evaluate OBJECTIVE --space` prints them.
The peers evaluate a point by writing it, as a JSON array, to
`quadtune evaluate OBJECTIVE --stdin`, one process per run, and read the cost
back; quadtune's own optimisers run as `quadtune tune`. So every method pays
for its evaluations with the same simulator, and the costs are comparable.

A benchmark, not a test: see benches/peers/README.md for the environment and
the README's "Tuning results" for the tables it printed.

    benches/peers/.venv/bin/python benches/peers/peers.py \
        --objectives paper,asmc --budgets 500,2000 --seeds 1-5 --jobs 2
"""

from __future__ import annotations

import argparse
import concurrent.futures
import contextlib
import csv
import json
import math
import os
import random
import shutil
import statistics
import subprocess
import sys
import tempfile
import time
import warnings
from dataclasses import dataclass, asdict
from pathlib import Path

ROOT = Path(__file__).resolve().parents[2]
SIGMA0 = 1.0 / 6.0  # of the box, as in the table and quadtune's default

# A method whose search depends on the budget it is given runs once per
# budget; the others run once at the largest budget, and the best after the
# first B evaluations of that run is their figure at budget B (the same
# number a run stopped at B would report).
BUDGET_AWARE = {"ngopt"}
# pycma's variants, screens of a change before quadtune builds it
# (docs/performance.md): its options beside those every pycma run has.
PYCMA_VARIANTS = {
    "pycma": {},
    # Selective mirroring with delay (pycma's CMA_mirrormethod 2): about a
    # sixth of each generation mirrors the last generation's worst.
    "pycma-mirrored": {"CMA_mirrors": True},
    # Samples clipped into the box and a quadratic penalty, with adaptive
    # weights, on the distance clipped (Hansen et al. 2009), in place of
    # the lin-quad transform.
    "pycma-penalty": {"BoundaryHandler": "BoundPenalty"},
    # Diagonal decoding (dd-CMA, Akimoto and Hansen 2020).
    "pycma-dd": {"CMA_diagonal_decoding": 1},
    # The rank-one and rank-mu learning rates of C doubled.
    "pycma-fastc": {"CMA_rankmu": 2.0, "CMA_rankone": 2.0},
    # CSA's damping halved.
    "pycma-damp": {"CSA_dampfac": 0.5},
    # Two-point step-size adaptation in place of CSA.
    "pycma-tpa": {"AdaptSigma": "CMAAdaptSigmaTPA"},
    # Not an option of pycma's: each generation samples 3λ points and a
    # Gaussian process of the evaluations so far picks the λ it predicts
    # best (turbo.Preselection).
    "pycma-gp": {"preselect": 3},
}


def pycma_option(cma, key, value):
    """An option's value for pycma: a class is named here, looked up in `cma`."""
    if key == "BoundaryHandler":
        return getattr(cma, value)
    if key == "AdaptSigma":
        return getattr(cma.sigma_adaptation, value)
    return value
# Trust-region Bayesian optimisation (turbo.py), a screen: the transform of
# the cost its Gaussian process fits.
TURBO_VARIANTS = {"turbo": "log", "turbo-rank": "rank", "turbo-clip": "clip"}
PEERS = ("optuna-cma", "ngopt", "optuna-tpe", "random", *PYCMA_VARIANTS, *TURBO_VARIANTS)


@dataclass
class Result:
    objective: str
    method: str
    seed: int
    budget: int
    best: float
    evaluations: int
    seconds: float


class Evaluator:
    """One `quadtune evaluate OBJECTIVE --stdin` process: a point in, its cost out."""

    def __init__(self, quadtune: str, objective: str):
        env = dict(os.environ, RAYON_NUM_THREADS="1")
        self.proc = subprocess.Popen(
            [quadtune, "evaluate", objective, "--stdin"],
            stdin=subprocess.PIPE,
            stdout=subprocess.PIPE,
            text=True,
            bufsize=1,
            env=env,
        )
        self.best = math.inf
        self.curve: list[float] = []  # best so far after each evaluation

    def __call__(self, x) -> float:
        point = [min(1.0, max(0.0, float(v))) for v in x]
        self.proc.stdin.write(json.dumps(point) + "\n")
        self.proc.stdin.flush()
        line = self.proc.stdout.readline()
        if not line:
            raise RuntimeError("quadtune evaluate exited early")
        answer = json.loads(line)
        if "error" in answer:
            raise RuntimeError(f"quadtune evaluate refused a point: {answer['error']}")
        cost = float(answer["cost"])
        self.best = min(self.best, cost)
        self.curve.append(self.best)
        return cost

    def close(self):
        self.proc.stdin.close()
        self.proc.wait()


def space(quadtune: str, objective: str) -> list[float]:
    out = subprocess.run(
        [quadtune, "evaluate", objective, "--space"],
        check=True,
        capture_output=True,
        text=True,
    ).stdout
    return json.loads(out)["start"]


def run_optuna(ev, x0, budget, seed, sampler_name):
    import optuna

    optuna.logging.set_verbosity(optuna.logging.WARNING)
    names = [f"x{i}" for i in range(len(x0))]
    dists = {k: optuna.distributions.FloatDistribution(0.0, 1.0) for k in names}
    if sampler_name == "cma":
        sampler = optuna.samplers.CmaEsSampler(
            x0=dict(zip(names, x0)), sigma0=SIGMA0, seed=seed
        )
    else:
        sampler = optuna.samplers.TPESampler(seed=seed)
    study = optuna.create_study(sampler=sampler)
    # The start is the first trial, as it is quadtune's first evaluation.
    study.enqueue_trial(dict(zip(names, x0)))
    for _ in range(budget):
        trial = study.ask(dists)
        study.tell(trial, ev([trial.params[k] for k in names]))


def run_pycma(ev, x0, budget, seed, variant):
    import cma

    variant = dict(variant)
    factor = variant.pop("preselect", 1)
    opts = {"bounds": [0.0, 1.0], "seed": seed, "verbose": -9, "maxfevals": budget}
    opts.update({k: pycma_option(cma, k, v) for k, v in variant.items()})
    es = cma.CMAEvolutionStrategy(x0, SIGMA0, opts)
    gp = None
    if factor > 1:
        from turbo import Preselection

        gp = Preselection(len(x0))
        gp.record(x0, ev(x0))
    else:
        ev(x0)
    used = 1
    while used < budget and not es.stop():
        if gp is not None and gp.ready():
            cand = es.ask(factor * es.popsize)
            xs = [cand[i] for i in gp.pick(cand, es.popsize)]
        else:
            xs = es.ask()
        left = budget - used
        fs = [ev(x) for x in xs[:left]]
        if gp is not None:
            for x, f in zip(xs, fs):
                gp.record(x, f)
        used += len(fs)
        if len(fs) < len(xs):
            break
        es.tell(xs, fs)


def run_ngopt(ev, x0, budget, seed):
    import numpy as np
    import nevergrad as ng

    # The same initial step as the CMA-ES methods (nevergrad's default, 1,
    # is the whole box).
    param = ng.p.Array(init=np.array(x0)).set_bounds(0.0, 1.0).set_mutation(sigma=SIGMA0)
    param.random_state = np.random.RandomState(seed)
    # In case any of NGOpt's members draws from numpy's or Python's global
    # generator. This is not enough: at 2000 evaluations on `asmc` (its
    # MetaModel over CmaFmin2) one seed still ends differently from run to
    # run, with PYTHONHASHSEED and BLAS threads fixed too (README.md).
    np.random.seed(seed)
    random.seed(seed)
    opt = ng.optimizers.NGOpt(parametrization=param, budget=budget, num_workers=1)
    for _ in range(budget):
        cand = opt.ask()
        opt.tell(cand, ev(cand.value))


def run_random(ev, x0, budget, seed):
    import numpy as np

    rng = np.random.default_rng(seed)
    ev(x0)
    for _ in range(budget - 1):
        ev(rng.uniform(0.0, 1.0, len(x0)))


def run_peer(quadtune, objective, method, seed, budget, x0):
    # The peers' advice about their own settings (NGOpt's portfolio members
    # on a small budget, say) is noise in a table run.
    warnings.filterwarnings("ignore")
    ev = Evaluator(quadtune, objective)
    start = time.monotonic()
    try:
        if method == "optuna-cma":
            run_optuna(ev, x0, budget, seed, "cma")
        elif method == "optuna-tpe":
            run_optuna(ev, x0, budget, seed, "tpe")
        elif method in PYCMA_VARIANTS and "preselect" in PYCMA_VARIANTS[method]:
            from threadpoolctl import threadpool_limits

            with threadpool_limits(1):  # as for turbo, below
                run_pycma(ev, x0, budget, seed, PYCMA_VARIANTS[method])
        elif method in PYCMA_VARIANTS:
            run_pycma(ev, x0, budget, seed, PYCMA_VARIANTS[method])
        elif method == "ngopt":
            run_ngopt(ev, x0, budget, seed)
        elif method == "random":
            run_random(ev, x0, budget, seed)
        elif method in TURBO_VARIANTS:
            from threadpoolctl import threadpool_limits
            from turbo import run_turbo

            # One BLAS thread: a sum's order, and so the run, is then the
            # seed's alone.
            with threadpool_limits(1):
                run_turbo(ev, x0, budget, seed, TURBO_VARIANTS[method])
        else:
            raise ValueError(method)
    finally:
        ev.close()
    return ev.curve, time.monotonic() - start


def run_quadtune(quadtune, objective, optimizer, seed, budget, keep=None):
    """A `quadtune tune` run: its optimiser's best cost, from summary.json.
    With `keep`, its run directory is kept there (its validation verdict
    among it), named after the objective, the method, the seed and the budget."""
    with contextlib.ExitStack() as stack:
        if keep is None:
            out = stack.enter_context(tempfile.TemporaryDirectory(prefix="quadtune-peers-"))
        else:
            name = f"{objective}-{optimizer.replace('/', '+') or 'default'}-s{seed}-b{budget}"
            out = str(Path(keep) / name)
            shutil.rmtree(out, ignore_errors=True)
        cmd = [
            quadtune, "tune", objective, "--budget", str(budget), "--seed", str(seed),
            "--threads", "1", "--out", out, "--json", "--quiet", "--no-plots",
        ]
        # NAME/STRATEGY picks a CMA-ES strategy too (quadtune:cmaes/tutorial).
        optimizer, _, strategy = optimizer.partition("/")
        if optimizer:
            cmd += ["--optimizer", optimizer]
        if strategy:
            cmd += ["--cmaes-strategy", strategy]
        start = time.monotonic()
        done = subprocess.run(cmd, capture_output=True, text=True)
        secs = time.monotonic() - start
        # `tune` exits 1 when validation fails; its summary is still the result.
        if done.returncode not in (0, 1) or not done.stdout.strip():
            raise RuntimeError(f"{' '.join(cmd)} failed: {done.stderr.strip()}")
        summary = json.loads(done.stdout)
        # The optimiser's best, as the peers' curves measure theirs: when it
        # failed validation and an earlier incumbent was offered instead, it is
        # the first rejected candidate.
        v = summary["validation"]
        best = v["rejected"][0]["cost"] if v["passed"] and v.get("rejected") else summary["best_cost"]
        return float(best), int(summary["evaluations"]), secs


def task(args):
    quadtune, objective, method, seed, budgets, x0, keep = args
    if method.startswith("quadtune"):
        optimizer = method.partition(":")[2]
        out = []
        for b in budgets:
            best, evals, secs = run_quadtune(quadtune, objective, optimizer, seed, b, keep)
            out.append(Result(objective, method, seed, b, best, evals, secs))
        return out
    if method in BUDGET_AWARE:
        out = []
        for b in budgets:
            curve, secs = run_peer(quadtune, objective, method, seed, b, x0)
            out.append(Result(objective, method, seed, b, curve[-1], len(curve), secs))
        return out
    top = max(budgets)
    curve, secs = run_peer(quadtune, objective, method, seed, top, x0)
    return [
        Result(objective, method, seed, b, curve[min(b, len(curve)) - 1], min(b, len(curve)),
               secs * min(b, len(curve)) / len(curve))
        for b in budgets
    ]


def quartiles(v):
    if len(v) < 2:
        return v[0], v[0]
    q = statistics.quantiles(v, n=4, method="inclusive")
    return q[0], q[2]


def table(results, objectives, budgets, methods, seeds):
    lines = []
    for obj in objectives:
        for b in budgets:
            lines.append(f"\n**{obj}, budget {b}** (best cost; seeds {seeds[0]}–{seeds[-1]})\n")
            lines.append("| method | median | IQR | per seed |")
            lines.append("|---|--:|--:|---|")
            rows = []
            for m in methods:
                # Only the seeds asked for: a CSV may hold more.
                v = [
                    r.best for s in seeds for r in results
                    if (r.objective, r.method, r.budget, r.seed) == (obj, m, b, s)
                ]
                if not v:
                    continue
                q1, q3 = quartiles(sorted(v))
                rows.append((statistics.median(v), m, q1, q3, v))
            for med, m, q1, q3, v in sorted(rows):
                per = ", ".join(f"{x:.3e}" for x in v)
                lines.append(f"| {m} | {med:.3e} | {q1:.3e} – {q3:.3e} | {per} |")
    return "\n".join(lines)


def seeds_arg(text):
    if "-" in text:
        a, b = text.split("-")
        return list(range(int(a), int(b) + 1))
    return [int(s) for s in text.split(",")]


def main():
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--quadtune", default=str(ROOT / "target/release/quadtune"))
    p.add_argument("--objectives", default="paper,asmc")
    p.add_argument("--budgets", default="500,2000")
    p.add_argument("--seeds", default="1-5", type=seeds_arg)
    p.add_argument(
        "--methods",
        default="quadtune,optuna-cma,pycma,ngopt",
        help="quadtune (its default optimiser), quadtune:NAME (another of its "
        f"optimisers), or a peer: {', '.join(PEERS)}",
    )
    p.add_argument("--jobs", type=int, default=2, help="runs at a time")
    p.add_argument(
        "--table-only", action="store_true",
        help="print the tables of the runs in --out (with --resume) and run nothing",
    )
    p.add_argument("--out", type=Path, help="CSV of every run (default runs/peers-<time>.csv)")
    p.add_argument(
        "--resume",
        action="store_true",
        help="keep the runs already in --out and run only the missing ones",
    )
    p.add_argument(
        "--keep", type=Path,
        help="keep quadtune's run directories (validation verdicts, histories) in this directory",
    )
    a = p.parse_args()

    objectives = a.objectives.split(",")
    budgets = sorted(int(b) for b in a.budgets.split(","))
    methods = a.methods.split(",")
    for m in methods:
        if not (m.startswith("quadtune") or m in PEERS):
            p.error(f"--methods: unknown method {m!r}; valid: quadtune, quadtune:NAME, {', '.join(PEERS)}")
    if not Path(a.quadtune).exists():
        p.error(f"--quadtune: {a.quadtune} does not exist (cargo build --release)")
    if a.resume and not a.out:
        p.error("--resume: name the CSV to resume with --out")
    if a.table_only and not a.resume:
        p.error("--table-only: give the runs with --out FILE --resume")
    out = a.out or ROOT / "runs" / time.strftime("peers-%Y%m%dT%H%M%SZ.csv", time.gmtime())
    out.parent.mkdir(parents=True, exist_ok=True)
    results = []
    if a.resume and out.exists():
        with open(out, newline="") as f:
            for row in csv.DictReader(f):
                results.append(
                    Result(
                        row["objective"], row["method"], int(row["seed"]), int(row["budget"]),
                        float(row["best"]), int(row["evaluations"]), float(row["seconds"]),
                    )
                )
    done = {(r.objective, r.method, r.seed, r.budget) for r in results}
    if a.table_only:
        # The tables of the runs on record, missing ones left out.
        print(table(results, objectives, budgets, methods, a.seeds))
        return

    starts = {o: space(a.quadtune, o) for o in objectives}
    tasks = [
        (a.quadtune, o, m, s, budgets, starts[o], a.keep)
        for o in objectives for s in a.seeds for m in methods
        if any((o, m, s, b) not in done for b in budgets)
    ]
    t0 = time.monotonic()
    with open(out, "a" if results else "w", newline="") as f:
        w = csv.DictWriter(f, fieldnames=list(Result.__dataclass_fields__))
        if not results:
            w.writeheader()
        with concurrent.futures.ProcessPoolExecutor(max_workers=a.jobs) as pool:
            futures = {pool.submit(task, t): t for t in tasks}
            failed = 0
            for n, fut in enumerate(concurrent.futures.as_completed(futures), 1):
                _, o, m, s = futures[fut][:4]
                elapsed = f"[{n}/{len(tasks)}, {time.monotonic() - t0:.0f} s]"
                try:
                    rows = fut.result()
                except Exception as e:  # one failed run must not discard the others
                    failed += 1
                    print(f"{elapsed} {o} {m} seed {s}: FAILED: {e!r}", file=sys.stderr, flush=True)
                    continue
                for r in rows:
                    if (r.objective, r.method, r.seed, r.budget) in done:
                        continue
                    results.append(r)
                    w.writerow(asdict(r))
                f.flush()
                best = ", ".join(f"{r.best:.4e} @{r.budget}" for r in rows)
                print(f"{elapsed} {o} {m} seed {s}: {best}", file=sys.stderr, flush=True)
    cpu = next(
        (l.split(":", 1)[1].strip() for l in open("/proc/cpuinfo") if l.startswith("model name")),
        "unknown CPU",
    )
    print(f"# quadtune against its peers ({cpu}, {os.cpu_count()} cores)")
    print(f"runs: {out}")
    print(table(results, objectives, budgets, methods, a.seeds))
    if failed:
        sys.exit(f"{failed} run(s) failed: see above; --resume runs them again")


if __name__ == "__main__":
    main()
