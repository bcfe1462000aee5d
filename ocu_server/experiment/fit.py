"""Fitting a switcher to the operators' own switches (the original procedure).

For each candidate parameter set (a grid) every HI trial's logged inputs are replayed through
the switcher (:mod:`~ocu_server.experiment.replay`) and compared with the times ``t_k`` (s) at
which the operator switched LOA in that trial (``loa_changed`` events, initiator
``operator``). Cost of one trial::

    j = sum_k |t_hat_k - t_k| + c * p

Matching (``match_cost``): each operator switch ``t_k`` is paired with at most one prediction
and each prediction with at most one operator switch; only pairs with
``|t_hat - t| <= window`` may be paired, and among those the pairing minimising the summed
``|t_hat - t|`` with the most pairs is taken (``scipy.optimize.linear_sum_assignment``; pairs
outside the window cost more than any number of in-window pairs, so they are never chosen).
An operator switch left unpaired (no prediction within the window) adds ``window`` (as if
matched at the window's edge). ``c`` = the number of predictions farther than ``window`` from
EVERY operator switch, each costing the penalty ``p``. (A second prediction within the window of
an already-paired switch is neither paired nor penalised.) The study cost is the sum over
trials; the best parameters minimise it (ties: the first in grid order).
"""

from __future__ import annotations

import itertools
from collections.abc import Iterable, Sequence
from concurrent.futures import Future, as_completed
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np
import numpy.typing as npt
from scipy.optimize import linear_sum_assignment

from ocu_server.experiment.errors import StudyError
from ocu_server.experiment.executor import Executor, SerialExecutor
from ocu_server.experiment.progress import FitProgress
from ocu_server.experiment.replay import (
    ReplayInputs,
    SwitcherConfig,
    logged_switch_times,
    needs_intent,
    replay_inputs,
    run_switcher,
    switcher_config_of,
)

if TYPE_CHECKING:  # a fit worker does not need the store (its imports take ~1 s)
    from ocu_server.experiment.store import Store

__all__ = [
    "FitResult",
    "FitTrial",
    "evaluate_grid",
    "fit_study",
    "fit_trials",
    "grid_points",
    "match_cost",
    "parse_grid",
    "study_fit_trials",
    "write_heatmap",
]

F64 = npt.NDArray[np.float64]


@dataclass(frozen=True)
class FitTrial:
    """One trial to fit against: its switcher inputs, its switcher configuration (the base the
    grid values replace fields of), and the operator's own switch times (s)."""

    label: str
    inputs: ReplayInputs
    base: SwitcherConfig
    operator_times: tuple[float, ...]


@dataclass(frozen=True)
class FitResult:
    """The grid (name -> values), the cost array (one axis per grid name, in order), the best
    parameters and their cost."""

    names: tuple[str, ...]
    values: tuple[tuple[float, ...], ...]
    cost: F64
    best: dict[str, float]
    best_cost: float
    trials: int


def parse_grid(spec: str) -> dict[str, list[float]]:
    """``"alpha=0.02:0.1:0.01,threshold=0.05:0.09:0.005"`` -> {name: values}; each range is
    ``start:stop:step`` with ``stop`` included, or a single value; names are switcher-config
    fields."""
    out: dict[str, list[float]] = {}
    for part in (p.strip() for p in spec.split(",") if p.strip()):
        name, eq, rng = part.partition("=")
        if not eq or not name.strip():
            raise ValueError(f"grid entry {part!r} is not name=start:stop:step")
        try:
            nums = [float(x) for x in rng.split(":")]
        except ValueError as exc:
            raise ValueError(f"grid entry {part!r}: not numbers") from exc
        if len(nums) == 1:
            vals = nums
        elif len(nums) == 3 and nums[2] > 0 and nums[1] >= nums[0]:
            n = round((nums[1] - nums[0]) / nums[2]) + 1
            vals = [round(nums[0] + i * nums[2], 12) for i in range(n)]
        else:
            raise ValueError(f"grid entry {part!r}: want start:stop:step with step > 0 "
                             "and stop >= start")
        out[name.strip()] = vals
    if not out:
        raise ValueError("empty grid")
    return out


def grid_points(grid: dict[str, list[float]]) -> list[dict[str, float]]:
    """All combinations, last name fastest."""
    names = list(grid)
    return [dict(zip(names, combo, strict=True)) for combo in itertools.product(*grid.values())]


def match_cost(predicted: Sequence[float], operator: Sequence[float], window: float,
               penalty: float) -> float:
    """``j`` of one trial (see the module docstring)."""
    tp = np.asarray(predicted, dtype=np.float64)
    to = np.asarray(operator, dtype=np.float64)
    if to.size == 0:
        return float(penalty * tp.size)
    if tp.size == 0:
        return float(window * to.size)
    d = np.abs(to[:, None] - tp[None, :])
    inside = d <= window + 1e-9
    c = int(np.count_nonzero(~inside.any(axis=0)))
    big = window * (to.size + 1) + 1.0  # more than any in-window pairing can cost
    rows, cols = linear_sum_assignment(np.where(inside, d, big))
    ok = inside[rows, cols]
    matched = float(d[rows, cols][ok].sum())
    missed = to.size - int(np.count_nonzero(ok))
    return matched + window * missed + c * penalty


def _config_with(base: SwitcherConfig, point: dict[str, float]) -> SwitcherConfig:
    fields = type(base).model_fields
    update: dict[str, Any] = {}
    for k, v in point.items():
        if k not in fields:
            raise ValueError(f"{type(base).__name__} has no parameter {k!r}")
        ann = fields[k].annotation
        update[k] = round(v) if ann is int else v
    return type(base).model_validate({**base.model_dump(), **update})


def _cost_of(trials: Sequence[FitTrial], point: dict[str, float], window: float,
             penalty: float) -> float:
    total = 0.0
    for tr in trials:
        pred = run_switcher(tr.inputs, _config_with(tr.base, point), keep_decisions=False)
        total += match_cost(pred.predicted_switch_times, tr.operator_times, window, penalty)
    return total


def _cost_chunk(args: tuple[Sequence[FitTrial], list[dict[str, float]], float, float]
                ) -> list[float]:
    trials, points, window, penalty = args
    return [_cost_of(trials, p, window, penalty) for p in points]


def evaluate_grid(trials: Sequence[FitTrial], grid: dict[str, list[float]], window: float,
                  penalty: float, executor: Executor | None = None, chunks: int = 8,
                  progress: FitProgress | None = None) -> F64:
    """The summed cost at every grid point (shape = the grid's lengths), in parallel: the
    points are split into ``chunks`` jobs of the executor (``progress``: told as each job
    finishes; the result does not depend on the order they finish in)."""
    if window <= 0:
        raise ValueError(f"window must be > 0 s, got {window}")
    points = grid_points(grid)
    ex = executor or SerialExecutor()
    k = max(1, min(chunks, len(points)))
    parts = [points[i::k] for i in range(k)]
    flat = np.empty(len(points), dtype=np.float64)
    if progress is not None:
        progress.start(len(points), k, len(trials))
    futures: dict[Future[list[float]], int] = {}
    reported: set[int] = set()
    try:
        for i, part in enumerate(parts):
            fut = ex.submit(_cost_chunk, (list(trials), part, window, penalty))
            futures[fut] = i
            if fut.done() and progress is not None:  # a serial executor ran it right away
                progress.part_done(len(part))
                reported.add(i)
        for fut in as_completed(futures):
            i = futures[fut]
            flat[i::k] = fut.result()
            if progress is not None and i not in reported:
                progress.part_done(len(parts[i]))
    finally:
        for fut in futures:
            fut.cancel()  # (after a failed part; finished futures ignore it)
    return flat.reshape([len(v) for v in grid.values()])


def fit_trials(trials: Sequence[FitTrial], grid: dict[str, list[float]], window: float,
               penalty: float, executor: Executor | None = None,
               progress: FitProgress | None = None) -> FitResult:
    """Evaluate the grid and pick the minimum. Raises ValueError (before any work is sent
    out) when a grid name is not a parameter of the trials' switcher configuration."""
    if trials:
        first = grid_points(grid)[0]
        for tr in trials:
            _config_with(tr.base, first)
    cost = evaluate_grid(trials, grid, window, penalty, executor, progress=progress)
    idx = np.unravel_index(int(np.argmin(cost)), cost.shape)
    names = tuple(grid)
    best = {n: float(grid[n][int(i)]) for n, i in zip(names, idx, strict=True)}
    return FitResult(names, tuple(tuple(v) for v in grid.values()), cost, best,
                     float(cost[idx]), len(trials))


def study_fit_trials(store: Store, study: str, switcher: str = "fuzzy",
                     modes: Iterable[str] = ("hi",)) -> list[FitTrial]:
    """The completed trials of ``study`` in the given control modes (default HI), with their
    operators' switch times."""
    want = set(modes)
    out: list[FitTrial] = []
    for tr in store.list_trials(study):
        if tr.status != "completed" or tr.kind == "baseline" or not tr.config:
            continue
        if tr.config.get("mode") not in want:
            continue
        log = store.load_log(tr.id)
        base = switcher_config_of(log, switcher)
        out.append(FitTrial(f"{tr.participant}/{tr.condition}#{tr.attempt}",
                            replay_inputs(log, intent=needs_intent(base)), base,
                            tuple(logged_switch_times(log, "operator"))))
    return out


def fit_study(store: Store, study: str, grid: dict[str, list[float]], window: float,
              penalty: float, switcher: str = "fuzzy",
              executor: Executor | None = None,
              progress: FitProgress | None = None) -> FitResult:
    """``ocu-sim fit``: the original procedure over the study's HI trials."""
    trials = study_fit_trials(store, study, switcher)
    if not trials:
        raise StudyError("no_trials", f"study {study!r} has no completed HI trials to fit")
    return fit_trials(trials, grid, window, penalty, executor, progress)


def write_heatmap(result: FitResult, path: str | Path, title: str = "fit cost") -> Path:
    """A PNG of the cost over the grid (heat map for two parameters, a curve for one); the
    best point is marked."""
    import matplotlib

    matplotlib.use("Agg")
    from matplotlib.figure import Figure

    p = Path(path)
    p.parent.mkdir(parents=True, exist_ok=True)
    fig = Figure(figsize=(6.4, 4.8), dpi=100)
    ax = fig.add_subplot()
    if len(result.names) == 1:
        ax.plot(result.values[0], result.cost, marker="o")
        ax.set_xlabel(result.names[0])
        ax.set_ylabel("cost (s)")
        ax.axvline(result.best[result.names[0]], color="red", linestyle="--")
    elif len(result.names) == 2:
        ys, xs = result.values
        im = ax.imshow(result.cost, origin="lower", aspect="auto", cmap="viridis",
                       extent=(_edges(xs)[0], _edges(xs)[1], _edges(ys)[0], _edges(ys)[1]))
        fig.colorbar(im, ax=ax, label="cost (s)")
        ax.set_xlabel(result.names[1])
        ax.set_ylabel(result.names[0])
        ax.plot([result.best[result.names[1]]], [result.best[result.names[0]]], marker="x",
                color="red", markersize=12, mew=2)
    else:
        raise ValueError("a heat map needs one or two grid parameters")
    ax.set_title(f"{title} (best {', '.join(f'{k}={v:g}' for k, v in result.best.items())})")
    fig.savefig(p)
    return p


def _edges(v: Sequence[float]) -> tuple[float, float]:
    if len(v) == 1:
        return v[0] - 0.5, v[0] + 0.5
    step = (v[-1] - v[0]) / (len(v) - 1)
    return v[0] - step / 2, v[-1] + step / 2
