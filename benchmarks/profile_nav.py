"""Profile of a whole sim_maze trial (pyinstrument, statistical): % of the run per function.

Run: ``PYTHONPATH=$PWD .venv/bin/python benchmarks/profile_nav.py [--case autonomy|human|study]
[--condition HI|MI|RI] [--seed N] [--top K] [--non-nav] [--warm] [--html out.html]``. Prints a
Markdown table of the functions with the largest *self* time (time spent in the function's own code,
numpy calls inside it included) and their *total* time (self + callees), both as % of the
profiled run, plus the run's CPU time.

``--case study`` profiles what a batch worker runs for one trial of the ``bench_batch.py`` study
(``run_trial_task``: the human operator model with its secondary tasks, the per-tick snapshot
and the recorder; participant 1, ``--condition``). ``--non-nav`` prints instead the functions
*outside* the navigation stack (``NAV_MODULES``) by their *own* time: their self time plus the
time of the library code (numpy, pydantic, json, ...) they call directly or through other
library code, i.e. everything a project function is answerable for; and the same per module.
"""

from __future__ import annotations

import argparse
import time
from collections import defaultdict
from pathlib import Path

from pyinstrument import Profiler
from pyinstrument.frame import SYNTHETIC_LEAF_IDENTIFIERS, Frame

from ocu_server.arena import load_arena
from ocu_server.trial import Trial, TrialConfig
from ocu_server.trial.runner import make_operator
from ocu_server.trial.types import Event

ROOT = str(Path(__file__).resolve().parents[1])


def _label(f: Frame) -> str:
    path = f.file_path or ""
    if "/ocu_server/" in path:
        path = "ocu_server/" + path.split("/ocu_server/", 1)[1]
    elif path.startswith(ROOT):
        path = path[len(ROOT) + 1:]
    elif "site-packages/" in path:
        path = path.split("site-packages/", 1)[1]
    return f"{path.removesuffix('.py').replace('/', '.')}:{f.function}"


def _walk(f: Frame, self_t: dict[str, float], total_t: dict[str, float],
          stack: tuple[str, ...]) -> None:
    name = _label(f)
    # pyinstrument keeps a function's own time in a synthetic "[self]" child
    real = [c for c in f.children if c.identifier not in SYNTHETIC_LEAF_IDENTIFIERS]
    self_t[name] += max(f.time - sum(c.time for c in real), 0.0)
    if name not in stack:  # inclusive time once per recursion chain
        total_t[name] += f.time
    for c in real:
        _walk(c, self_t, total_t, (*stack, name))


NAV_MODULES = ("ocu_server.nav.", "ocu_server.sim.laser:")
"""The navigation stack (other work streams), left out of ``--non-nav``."""


def _own(f: Frame, own_t: dict[str, float], owner: str) -> None:
    """Self time of library frames charged to the nearest ``ocu_server`` caller."""
    name = _label(f)
    if name.startswith("ocu_server."):
        owner = name
    real = [c for c in f.children if c.identifier not in SYNTHETIC_LEAF_IDENTIFIERS]
    own_t[owner] += max(f.time - sum(c.time for c in real), 0.0)
    for c in real:
        _own(c, own_t, owner)


def _study_task(condition: str, seed: int) -> float:
    """One trial of the bench_batch study as a batch worker runs it (participant 1)."""
    from bench_study import bench_study  # benchmarks/ is on sys.path as a script

    from ocu_server.experiment.batch import TrialTask, run_trial_task
    from ocu_server.experiment.session import trial_seed
    from ocu_server.operators.population import PopulationModel, participant_seed

    study = bench_study(seed)
    cond = study.condition(condition)
    order = study.order_for(0).index(condition)
    params = PopulationModel().sample(participant_seed(study.seed, 0)).model_dump_json()
    task = TrialTask(f"bench/SIM01/{order}", 1, "condition", trial_seed(study, 0, order, 0),
                     study.trial_config(cond), load_arena("sim_maze"), None, "human", params,
                     study.recording)
    return run_trial_task(task).sim_time_s


def run(case: str, seed: int, condition: str = "MI") -> float:
    if case == "study":
        return _study_task(condition, seed)
    arena = load_arena("sim_maze")
    if case == "autonomy":
        cfg = TrialConfig(mode="autonomy", switcher="none", max_time_s=900.0)
        op = make_operator("waypoints", arena, seed)
    else:
        cfg = TrialConfig(mode="mi", switcher="fuzzy", max_time_s=900.0)
        op = make_operator("human", arena, seed)
    trial = Trial(arena, cfg, seed=seed)
    events: list[Event] = []
    while not trial.ended:
        events = trial.step(op.act(trial.snapshot(), events))
    return trial.t


def _print_non_nav(root: Frame, whole: float, total_t: dict[str, float], top: int) -> None:
    own_t: dict[str, float] = defaultdict(float)
    _own(root, own_t, "(outside ocu_server)")
    nav = sum(t for n, t in own_t.items() if n.startswith(NAV_MODULES))
    rest = {n: t for n, t in own_t.items() if not n.startswith(NAV_MODULES)}
    print(f"navigation stack {100 * nav / whole:.1f} %, everything else "
          f"{100 * sum(rest.values()) / whole:.1f} % (own time)")
    print("| function (outside navigation) | own % | total % |")
    print("| --- | ---: | ---: |")
    for name, t in sorted(rest.items(), key=lambda kv: -kv[1])[:top]:
        print(f"| `{name}` | {100 * t / whole:.1f} | {100 * total_t.get(name, t) / whole:.1f} |")
    mods: dict[str, float] = defaultdict(float)
    for name, t in rest.items():
        mods[name.split(":", 1)[0]] += t
    print("| module (outside navigation) | own % |")
    print("| --- | ---: |")
    for name, t in sorted(mods.items(), key=lambda kv: -kv[1])[:top]:
        print(f"| `{name}` | {100 * t / whole:.1f} |")


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--case", choices=("autonomy", "human", "study"), default="autonomy")
    ap.add_argument("--condition", choices=("HI", "MI", "RI"), default="MI",
                    help="with --case study: the condition")
    ap.add_argument("--non-nav", action="store_true",
                    help="the functions outside the navigation stack, by own time")
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--top", type=int, default=25)
    ap.add_argument("--html", type=Path, default=None)
    ap.add_argument("--warm", action="store_true",
                    help="run the trial once before the profiled run (leaves out one-off "
                    "imports and first calls, as in a batch worker's later trials)")
    a = ap.parse_args()
    try:  # load (or compile) the compiled kernels outside the profile
        from ocu_server.nav import kernels
        kernels.warm_up()
        from ocu_server.nav import planner_kernels
        planner_kernels.warm_up_global()
    except ImportError:  # the code before issue 13 had none
        pass
    if a.warm:
        run(a.case, a.seed, a.condition)
    prof = Profiler(interval=0.0005)
    c0 = time.process_time()
    prof.start()
    sim = run(a.case, a.seed, a.condition)
    prof.stop()
    cpu = time.process_time() - c0
    session = prof.last_session
    assert session is not None
    root = session.root_frame()
    assert root is not None
    self_t: dict[str, float] = defaultdict(float)
    total_t: dict[str, float] = defaultdict(float)
    _walk(root, self_t, total_t, ())
    whole = root.time
    print(f"{a.case} seed {a.seed}: {sim:.1f} s simulated, {cpu:.2f} s CPU under the profiler "
          f"({sim / cpu:.1f}x real time with profiling overhead)")
    if a.non_nav:
        _print_non_nav(root, whole, total_t, a.top)
    else:
        print("| function | self % | total % |")
        print("| --- | ---: | ---: |")
        for name, t in sorted(self_t.items(), key=lambda kv: -kv[1])[:a.top]:
            print(f"| `{name}` | {100 * t / whole:.1f} | {100 * total_t[name] / whole:.1f} |")
    if a.html is not None:
        a.html.write_text(prof.output_html())


if __name__ == "__main__":
    main()
