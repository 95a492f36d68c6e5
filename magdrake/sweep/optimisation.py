"""A study with an ``objective``: differential evolution over its parameters, each generation one
batch through the executor, every evaluation a row (see :mod:`magdrake.sweep`)."""
from __future__ import annotations

import math

import numpy as np

from ..study import Study, make_variant
from .executors import open_executor
from .results import DONE_STATUSES, ResultsStore, describe_row, flatten_row, result_columns
from .resume import row_variant, stored_variant_problem
from .tasks import SweepContext


FAILED_ENERGY = 1e12
INFEASIBLE = 1e9


class _Optimisation:
    """The objective of differential evolution over a study's parameters, evaluated in batches."""

    def __init__(self, study: Study, ctx: SweepContext, store: ResultsStore, executor, kinds, on_row, log):
        self.study, self.ctx, self.store, self.ex = study, ctx, store, executor
        self.kinds, self.on_row, self.log = kinds, on_row, log
        self.batch = 0
        self.evaluations = 0
        self.seen: set = set()
        self.bounds, self.log_scale, self.integrality = [], [], []
        for p in study.parameters:
            lo, hi = (p.range if p.range else (p.low, p.high))
            lo, hi = min(lo, hi), max(lo, hi)
            logs = p.distribution == "log-uniform"
            self.log_scale.append(logs)
            self.bounds.append((math.log(lo), math.log(hi)) if logs else (lo, hi))
            self.integrality.append(bool(p.integer) and not logs)

    def params(self, x) -> dict:
        out = {}
        for p, xi, logs in zip(self.study.parameters, np.atleast_1d(x), self.log_scale):
            v = math.exp(xi) if logs else float(xi)
            out[p.path] = int(round(v)) if p.integer else v
        return out

    def value(self, row: dict, name: str):
        v = row.get(f"param:{name}", row.get(f"metric:{name}"))
        return float(v) if isinstance(v, (int, float)) and not isinstance(v, bool) else float("nan")

    def energy(self, row: dict) -> tuple[float, bool]:
        """(energy, feasible) of a row: see the module docstring."""
        obj = self.study.objective
        f = self.value(row, obj.metric)
        if row["status"] != "ok" or not math.isfinite(f):
            return FAILED_ENERGY, False
        violation = 0.0
        for c in obj.constraints:
            v = self.value(row, c.metric)
            if not math.isfinite(v):
                return FAILED_ENERGY, False
            for bound, excess in ((c.min, (c.min - v) if c.min is not None else 0.0),
                                  (c.max, (v - c.max) if c.max is not None else 0.0)):
                if excess > 0:
                    violation += excess / max(abs(bound), 1e-12)
        if violation > 0:
            return INFEASIBLE * (1.0 + violation), False
        return obj.sign * f, True

    def evaluate(self, xs, batch: int) -> list:
        variants = [make_variant(self.params(x)) for x in xs]
        self.seen.update(v.variant_id for v in variants)
        todo = {}
        for v in variants:
            r = self.store.rows.get(v.variant_id)
            if r is not None and row_variant(r, self.study) is None:  # its parameters are not v's
                why = stored_variant_problem(self.store, self.study, self.ctx, r, v)
                self.log(f"resume: variant {v.variant_id}: {why or 'its parameters do not give its id'}; "
                         f"running it again")
                del self.store.rows[v.variant_id]
                r = None
            if (r is None or r.get("status") not in DONE_STATUSES) and v.variant_id not in todo:
                todo[v.variant_id] = v
        for raw in self.ex.run(self.ctx.task(v) for v in todo.values()):
            row = flatten_row(raw, self.study, self.kinds, source="optimizer", batch=batch)
            row["energy"], row["feasible"] = self.energy(row)
            self.store.add(row)
            self.evaluations += 1
            self.log(f"[gen {batch} #{self.evaluations}] {row['variant_id']} {row['status']:8s} "
                     f"energy {row['energy']:.6g}  {describe_row(row, self.study)}")
            if self.on_row is not None:
                self.on_row(row)
        energies = []
        for v in variants:
            row = self.store.rows[v.variant_id]
            e, feasible = self.energy(row)  # rows from earlier runs get their energy here
            row["energy"], row["feasible"] = e, feasible
            energies.append(e)
        return energies

    def map(self, func, iterable) -> list:
        """The ``workers=`` map of differential_evolution: one generation as one batch."""
        energies = self.evaluate(list(iterable), self.batch)
        self.batch += 1
        return energies

    def __call__(self, x) -> float:
        return self.evaluate([x], -1)[0]


def optimise(study, ctx, store, summary, workers, scheduler, client, on_row, log, host=None) -> None:
    from scipy.optimize import differential_evolution

    cfg = study.objective.optimizer
    _, kinds = result_columns(study)
    with open_executor(workers, scheduler, client, ctx.out_dir, log, host) as ex:
        summary.executor = ex.description
        opt = _Optimisation(study, ctx, store, ex, kinds, on_row, log)
        n = len(study.parameters)
        log(f"{study.name}: differential evolution over {n} parameter(s), population "
            f"{max(5, cfg.popsize * n)}, up to {cfg.maxiter} generations, on {ex.description}")
        mutation = cfg.mutation[0] if len(cfg.mutation) == 1 else tuple(cfg.mutation)
        res = differential_evolution(
            opt, opt.bounds, workers=opt.map, updating="deferred", polish=False, maxiter=cfg.maxiter,
            popsize=cfg.popsize, tol=cfg.tol, mutation=mutation,
            recombination=cfg.recombination, init=cfg.init, rng=cfg.seed,
            integrality=opt.integrality if any(opt.integrality) else None)
    best = make_variant(opt.params(res.x))
    row = store.rows.get(best.variant_id, {})
    energy, feasible = opt.energy(row) if row else (float("nan"), False)
    summary.optimum = {"variant_id": best.variant_id, "params": best.params, "energy": energy,
                       "feasible": feasible, "objective": study.objective.metric,
                       "objective_value": opt.value(row, study.objective.metric) if row else None,
                       "sense": study.objective.sense, "nfev": int(res.nfev), "nit": int(res.nit),
                       "evaluated_now": opt.evaluations, "message": str(res.message),
                       "run_dir": row.get("run_dir", "")}
    summary.total = len(opt.seen)
    summary.executed = opt.evaluations
    summary.skipped = len(opt.seen) - opt.evaluations
    from ..runner import write_json

    write_json(ctx.out_dir / "optimum.json", summary.optimum)
