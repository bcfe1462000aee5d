#!/usr/bin/env python3
"""Generate ``tests/data/fuzzy_golden.json``: the shipped ``emics.fll`` evaluated by the
reference implementation over a 101 x 81 grid, plus probe points.

Oracle decision: **the C++ fuzzylite 6.0 ``fuzzylite`` binary** (Debian package ``fuzzylite``,
``apt-get install fuzzylite``). It is the library family the original EMICS ran (fuzzylite
4/6, C++) and has the 1e-6 vertex tolerance that EMICS.md requires, so it is the ideal
oracle: ``fuzzylite -i emics.fll -of fld -d inputs.fld -o out.fld -decimals 17`` evaluates the
FLL file on a data table. Inputs are written with ``repr`` (shortest round-trip decimal, so the
C++ ``istringstream`` parse gives the identical double); outputs are printed with 17 fixed
decimals (|output| <= 1, so the decimal error is < 1e-17, far below the 1e-12 test tolerance).

Cross-check (optional, ``--pyfuzzylite``): a throwaway venv under /tmp with
``pyfuzzylite==8.0.6`` and ``numpy<2`` (its pin) evaluates the same grid; the cells where it
differs from the C++ oracle are recorded under ``pyfuzzylite_differences`` with the reason.
pyfuzzylite 8 compares vertices strictly, so cells whose inputs lie within 1e-6 of a vertex
(e.g. speed = -0.4 + 37*0.01 = -0.030000000000000027, or error = 0.10000000000000002) get
different memberships or NaN. Our engine follows the C++ oracle; the tests assert every grid
cell against it.

Grid (exact float expressions, evaluated in Python binary64):
``error_i = i * 0.001`` for i in 0..100 and ``speed_j = -0.4 + j * 0.01`` for j in 0..80
(``i`` and ``j`` are Python ints promoted to float before the multiply).

Probes: the decision boundary at speed 0.2 (largest non-firing E and its next float, found by
bisection with our engine and then *confirmed by the oracle*), the warm-up mean of sixteen
0.1 samples (0.10000000000000002), the EMICS.md sample points, and the narrow speed band
-0.02571.. < speed < -0.025 where the oracle fires on a rule-2/rule-3 tie.

Also writes ``tests/data/fuzzy_golden_extra.json``: a second FLL engine (embedded in the
file) exercising the rest of the supported FLL subset, evaluated by the same oracle.

Result of the pyfuzzylite cross-check for the shipped emics.fll: 0 of the 8181 grid cells
differ (grid inputs near vertices still give the same outputs); 7 probes differ: the warm-up
mean 0.10000000000000002 (pyfuzzylite: NaN, every membership 0), speed -0.025 with E = 0.1
(rule-2/rule-3 tie within 1e-6 in C++), and the decision boundary E = 0.07357142000000001
(C++ fires when large >= medium - 1e-6, pyfuzzylite only when large >= medium).

Also writes ``tests/data/fuzzy_golden_switchers.json`` (``--switchers`` writes ONLY that file, so
the EMICS tables above stay untouched): the operator-state / intent rule bases
``switching/switchers/ca.fll`` and ``hier.fll`` (``First`` activation, ``very`` hedge) over
grids through FOLLOWUPS.md's rule thresholds, and a third engine exercising ``First(n,
threshold)`` with n > 1 and the hedges ``very``, ``somewhat``, ``not very``, all evaluated by
the same C++ oracle.

Usage: ``python scripts/gen_fuzzy_golden.py [--pyfuzzylite] [--switchers]
[--out tests/data/fuzzy_golden.json]``
"""

from __future__ import annotations

import argparse
import hashlib
import json
import math
import shutil
import subprocess
import sys
import tempfile
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
FLL = ROOT / "ocu_server" / "switching" / "emics.fll"
sys.path.insert(0, str(ROOT))

N_ERROR, N_SPEED = 101, 81


def grid() -> tuple[list[float], list[float]]:
    errors = [i * 0.001 for i in range(N_ERROR)]
    speeds = [-0.4 + j * 0.01 for j in range(N_SPEED)]
    return errors, speeds


def run_oracle(points: list[tuple[float, float]], workdir: Path) -> list[float]:
    """Evaluate (error, speed) points with the C++ fuzzylite binary."""
    exe = shutil.which("fuzzylite")
    if exe is None:
        sys.exit("fuzzylite binary not found: apt-get install fuzzylite")
    fld_in = workdir / "inputs.fld"
    fld_out = workdir / "outputs.fld"
    fld_in.write_text("error speed\n" + "".join(f"{e!r} {s!r}\n" for e, s in points))
    subprocess.run([exe, "-i", str(FLL), "-of", "fld", "-d", str(fld_in), "-o", str(fld_out),
                    "-decimals", "17", "-dheader", "true", "-dinputs", "true"], check=True,
                   capture_output=True)
    lines = fld_out.read_text().split("\n")
    assert lines[0].split() == ["error", "speed", "change_LOA"], lines[0]
    rows = [ln.split() for ln in lines[1:] if ln.strip()]
    assert len(rows) == len(points), (len(rows), len(points))
    out = []
    for (e, s), row in zip(points, rows, strict=True):
        # the echoed inputs (17 decimals) must be our doubles
        assert abs(float(row[0]) - e) < 1e-16 and abs(float(row[1]) - s) < 1e-16, (row, e, s)
        out.append(float(row[2]))
    return out


def oracle_version() -> str:
    try:
        res = subprocess.run(["dpkg-query", "-W", "-f", "${Version}", "fuzzylite"],
                             capture_output=True, text=True, check=True)
        return f"fuzzylite (C++) Debian package {res.stdout.strip()}"
    except (OSError, subprocess.CalledProcessError):
        return "fuzzylite (C++) binary, version unknown"


PYFL_SNIPPET = r"""
import json, sys
import fuzzylite as fl
engine = fl.FllImporter().from_string(open(sys.argv[1]).read())
pts = json.load(open(sys.argv[2]))
res = []
for e, s in pts:
    engine.input_variable("error").value = e
    engine.input_variable("speed").value = s
    engine.process()
    v = float(engine.output_variable("change_LOA").value)
    res.append(None if v != v else v)
print(json.dumps({"version": fl.__version__, "outputs": res}))
"""


def run_pyfuzzylite(points: list[tuple[float, float]], workdir: Path) -> tuple[str, list[float]]:
    venv = Path(tempfile.gettempdir()) / "ocu-pyfuzzylite-venv"
    py = venv / "bin" / "python"
    if not py.exists():
        subprocess.run([sys.executable, "-m", "venv", str(venv)], check=True)
        subprocess.run([str(py), "-m", "pip", "install", "-q", "pyfuzzylite==8.0.6", "numpy<2"],
                       check=True)
    (workdir / "pts.json").write_text(json.dumps(points))
    (workdir / "pyfl.py").write_text(PYFL_SNIPPET)
    res = subprocess.run([str(py), str(workdir / "pyfl.py"), str(FLL), str(workdir / "pts.json")],
                         check=True, capture_output=True, text=True)
    data = json.loads(res.stdout.strip().splitlines()[-1])
    outs = [math.nan if v is None else float(v) for v in data["outputs"]]
    return str(data["version"]), outs


def near_vertex(e: float, s: float) -> list[str]:
    """Which inputs lie within 1e-6 of (but not exactly on) a term vertex of emics.fll."""
    from ocu_server.switching.fuzzy import default_engine

    eng = default_engine()
    notes = []
    for name, x in (("error", e), ("speed", s)):
        for term in eng.spec.inputs[name].terms.values():
            for attr in ("a", "b", "c", "d"):
                v = getattr(term, attr, None)
                if v is not None and x != v and abs(x - v) < 1e-6:
                    notes.append(f"{name}={x!r} is within 1e-6 of vertex {v!r} of {term.name}")
    return notes


def boundary_probes() -> list[tuple[float, float, str]]:
    from ocu_server.switching.fuzzy import default_engine

    eng = default_engine()
    lo, hi = 0.07, 0.0736  # lo does not fire, hi fires (speed 0.2)
    assert eng.evaluate(error=lo, speed=0.2) < 0 < eng.evaluate(error=hi, speed=0.2)
    while math.nextafter(lo, 1.0) < hi:
        mid = 0.5 * (lo + hi)
        if mid in (lo, hi):
            break
        if eng.evaluate(error=mid, speed=0.2) > 0:
            hi = mid
        else:
            lo = mid
    probes = [(lo, 0.2, "boundary: largest E that does not fire at speed 0.2"),
              (hi, 0.2, "boundary: smallest E that fires at speed 0.2")]
    for s in (-0.025, 0.0, 0.4):
        probes += [(lo, s, f"boundary E (no fire) at speed {s}"),
                   (hi, s, f"boundary E (fires) at speed {s}")]
    return probes


#: A second engine exercising every supported FLL feature (all term kinds, term heights,
#: SOM / MOM / Centroid, odd resolutions, lock-range on an input and an output, default
#: values, lock-previous, rule weights, ``not`` / double ``not``, ``and`` / ``or`` precedence,
#: parentheses, several conclusions). Rows are evaluated in order by one engine (the C++ FLD
#: exporter does not restart between rows), so ``lock-previous`` state carries over.
EXTRA_FLL = """\
Engine: extra
description: exercises every supported FLL feature
InputVariable: a
  enabled: true
  range: 0.000 1.000
  lock-range: true
  term: low Ramp 0.600 0.100
  term: mid Triangle 0.200 0.500 0.800
  term: high Ramp 0.400 0.900
  term: band Rectangle 0.300 0.450
InputVariable: b
  enabled: true
  range: -1.000 1.000
  lock-range: false
  term: neg Trapezoid -1.000 -1.000 -0.500 0.000
  term: pos Trapezoid 0.000 0.500 1.000 1.000 0.800
  term: mid Triangle -0.500 0.000 0.500
OutputVariable: lom
  enabled: true
  range: 0.000 1.000
  lock-range: false
  aggregation: Maximum
  defuzzifier: LargestOfMaximum 37
  default: nan
  lock-previous: false
  term: small Triangle 0.000 0.250 0.500
  term: big Trapezoid 0.400 0.700 0.800 1.000
  term: flat Rectangle 0.100 0.900 0.300
OutputVariable: som
  enabled: true
  range: -2.000 3.000
  lock-range: false
  aggregation: Maximum
  defuzzifier: SmallestOfMaximum 150
  default: 0.250
  lock-previous: true
  term: small Ramp 1.000 -2.000
  term: big Ramp 0.000 3.000
OutputVariable: mom
  enabled: true
  range: 0.000 10.000
  lock-range: true
  aggregation: Maximum
  defuzzifier: MeanOfMaximum 333
  default: -5.000
  lock-previous: false
  term: low Trapezoid 0.000 1.000 3.000 5.000
  term: high Triangle 4.000 7.000 10.000 0.900
OutputVariable: cen
  enabled: true
  range: -1.000 1.000
  lock-range: false
  aggregation: Maximum
  defuzzifier: Centroid 200
  default: nan
  lock-previous: false
  term: left Triangle -1.000 -0.500 0.000
  term: right Ramp -0.200 1.000
  term: box Rectangle -0.300 0.300 0.500
RuleBlock: r
  enabled: true
  conjunction: Minimum
  disjunction: Maximum
  implication: Minimum
  activation: General
  rule: if a is low and (b is neg or b is mid) then lom is small and cen is left
  rule: if a is high or a is band and b is not pos then lom is big with 0.7
  rule: if a is mid and b is not neg then lom is flat
  rule: if (a is not not mid or b is pos) and a is not high then som is small and mom is low
  rule: if a is high and b is pos then som is big and mom is high and cen is right
  rule: if b is mid then cen is box with 0.5
  rule: if a is band then mom is not high
"""


def extra_points() -> list[tuple[float, float]]:
    import numpy as np

    pts = [(a, b)
           for a in (0.0, 0.1, 0.2, 0.3, 0.4, 0.45, 0.5, 0.6, 0.8, 0.9, 1.0, 1.2, -0.1,
                     0.1 + 5e-7, 0.45 + 9e-7, 0.3 - 5e-7)
           for b in (-1.0, -0.5, 0.0, 0.5, 1.0, 0.25, -0.25, 5e-7, -2.0)]
    rng = np.random.default_rng(7)
    pts += [(float(rng.uniform(-0.1, 1.1)), float(rng.uniform(-1.1, 1.1))) for _ in range(400)]
    return pts


def run_oracle_generic(fll_text: str, names: list[str], points: list[tuple[float, ...]],
                       workdir: Path) -> list[list[float]]:
    """Evaluate rows of input values with the C++ binary; returns the output columns."""
    exe = shutil.which("fuzzylite")
    if exe is None:
        sys.exit("fuzzylite binary not found: apt-get install fuzzylite")
    fll_path = workdir / "engine.fll"
    fll_path.write_text(fll_text)
    fld_in, fld_out = workdir / "gin.fld", workdir / "gout.fld"
    fld_in.write_text(" ".join(names) + "\n"
                      + "".join(" ".join(repr(v) for v in row) + "\n" for row in points))
    subprocess.run([exe, "-i", str(fll_path), "-of", "fld", "-d", str(fld_in), "-o",
                    str(fld_out), "-decimals", "17", "-dheader", "true", "-dinputs", "false"],
                   check=True, capture_output=True)
    lines = [ln for ln in fld_out.read_text().split("\n") if ln.strip()]
    rows = [[float(x) for x in ln.split()] for ln in lines[1:]]
    assert len(rows) == len(points)
    return rows


def write_extra(out: Path, workdir: Path) -> None:
    pts = extra_points()
    rows = run_oracle_generic(EXTRA_FLL, ["a", "b"], list(pts), workdir)
    header = next(ln for ln in (workdir / "gout.fld").read_text().split("\n") if ln.strip())
    doc = {"generator": {"script": "scripts/gen_fuzzy_golden.py", "oracle": oracle_version()},
           "fll": EXTRA_FLL, "inputs": ["a", "b"], "outputs": header.split(),
           "rows": [{"in": list(p), "out": [None if math.isnan(v) else v for v in r]}
                    for p, r in zip(pts, rows, strict=True)]}
    out.write_text(json.dumps(doc, indent=1) + "\n")
    print(f"wrote {out} ({len(pts)} rows)")


SWITCHER_DIR = ROOT / "ocu_server" / "switching" / "switchers"

#: A small engine for ``First(n, threshold)`` with n = 2 and every supported hedge.
HEDGES_FLL = """\
Engine: hedges
InputVariable: a
  enabled: true
  range: 0.000 1.000
  lock-range: false
  term: low Ramp 0.700 0.000
  term: high Ramp 0.300 1.000
InputVariable: b
  enabled: true
  range: 0.000 1.000
  lock-range: false
  term: low Triangle 0.000 0.000 0.800
  term: high Trapezoid 0.200 0.600 1.000 1.000
OutputVariable: y
  enabled: true
  range: 0.000 1.000
  lock-range: false
  aggregation: Maximum
  defuzzifier: Centroid 100
  default: nan
  lock-previous: false
  term: s Triangle 0.000 0.200 0.400
  term: m Triangle 0.300 0.500 0.700
  term: l Triangle 0.600 0.800 1.000
RuleBlock: first2
  enabled: true
  conjunction: Minimum
  disjunction: Maximum
  implication: Minimum
  activation: First 2 0.3
  rule: if a is very high and b is somewhat high then y is l
  rule: if a is not very low then y is m
  rule: if b is very low or a is somewhat low then y is s
  rule: if a is high then y is very s
"""

#: Grids through the FOLLOWUPS.md thresholds (first rule > 0) of ca.fll / hier.fll.
SW_ERRORS = [0.0, 0.02, 0.05, 0.06, 0.065, 0.07, 0.0736, 0.075, 0.08, 0.085, 0.09, 0.1]
SW_SPEEDS = [-0.4, -0.1, -0.03, -0.025, -0.02, 0.0, 1e-7, 0.02, 0.1, 0.4]
SW_LOAS = [0.0, 1.0, 2.0]
SW_CAS = [0.0, 10.0, 18.0, 19.0, 20.0, 22.0, 25.0, 50.0]
SW_BOIRS = [0.0, 0.3, 0.45, 0.5, 0.55, 0.6, 0.8, 1.0]


def write_switchers(out: Path, workdir: Path) -> None:
    import itertools

    engines: dict[str, object] = {}
    ca_names = ["error", "speed", "current_loa", "cognitive_availability"]
    ca_pts = [tuple(p) for p in itertools.product(SW_ERRORS, SW_SPEEDS, SW_LOAS, SW_CAS)]
    hier_names = [*ca_names, "boir"]
    hier_pts = [tuple(p) for p in itertools.product(SW_ERRORS, SW_SPEEDS, SW_LOAS,
                                                    [*SW_CAS[::2], 20.0], SW_BOIRS)]
    hedge_pts = [(a / 20.0, b / 20.0) for a in range(21) for b in range(21)]
    for name, text, names, pts in (
            ("ca", (SWITCHER_DIR / "ca.fll").read_text(), ca_names, ca_pts),
            ("hier", (SWITCHER_DIR / "hier.fll").read_text(), hier_names, hier_pts),
            ("hedges", HEDGES_FLL, ["a", "b"], hedge_pts)):
        rows = run_oracle_generic(text, names, list(pts), workdir)
        engines[name] = {
            "fll_sha256": hashlib.sha256(text.encode()).hexdigest(),
            "fll": text if name == "hedges" else f"ocu_server/switching/switchers/{name}.fll",
            "inputs": names,
            "rows": [[*p, None if math.isnan(r[0]) else r[0]]
                     for p, r in zip(pts, rows, strict=True)],
        }
    doc = {"generator": {"script": "scripts/gen_fuzzy_golden.py --switchers",
                         "oracle": oracle_version()},
           "layout": "rows = [input values in 'inputs' order..., first output (null = NaN)]",
           "engines": engines}
    out.write_text(json.dumps(doc, separators=(",", ":")) + "\n")
    print(f"wrote {out} ({len(ca_pts)} ca, {len(hier_pts)} hier, {len(hedge_pts)} hedges rows)")


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--out", type=Path, default=ROOT / "tests" / "data" / "fuzzy_golden.json")
    ap.add_argument("--pyfuzzylite", action="store_true",
                    help="also evaluate with pyfuzzylite 8 in a /tmp venv and record differences")
    ap.add_argument("--switchers", action="store_true",
                    help="write only fuzzy_golden_switchers.json (ca.fll, hier.fll, hedges)")
    args = ap.parse_args()
    if args.switchers:
        with tempfile.TemporaryDirectory() as tmp:
            write_switchers(args.out.with_name("fuzzy_golden_switchers.json"), Path(tmp))
        return
    errors, speeds = grid()
    points = [(e, s) for e in errors for s in speeds]
    probes: list[tuple[float, float, str]] = [
        (0.07, 0.2, "EMICS.md sample"), (0.0735, 0.2, "EMICS.md sample"),
        (0.0736, 0.2, "EMICS.md sample"), (0.08, 0.2, "EMICS.md sample"),
        (sum([0.1] * 16) / 16, 0.2, "warm-up mean of sixteen 0.1 samples"),
        (sum([0.1] * 16) / 16, 0.0, "warm-up mean of sixteen 0.1 samples, standing"),
        (0.074, -0.0252, "tie band: rule 2 == rule 3 (fires)"),
        (0.074, -0.0256, "outside tie band (no fire)"),
        (0.0738, -0.0253, "tie band: rule 2 == rule 3 (fires)"),
        (0.0745, -0.0253, "tie band edge: rule 3 > rule 2 (no fire)"),
        (0.1, -0.0251, "large error, reversing (no fire)"),
        (0.1, -0.025, "large error at -0.025 (fires)"),
        (0.1, -0.4, "large error, full reverse (no fire)"),
        *boundary_probes(),
    ]
    with tempfile.TemporaryDirectory() as tmp:
        work = Path(tmp)
        allpts = points + [(e, s) for e, s, _ in probes]
        outs = run_oracle(allpts, work)
        grid_out = outs[:len(points)]
        probe_out = outs[len(points):]
        doc: dict[str, object] = {
            "generator": {
                "script": "scripts/gen_fuzzy_golden.py",
                "oracle": oracle_version(),
                "command": "fuzzylite -i emics.fll -of fld -d inputs.fld -o outputs.fld "
                           "-decimals 17 -dheader true -dinputs true",
            },
            "fll_sha256": hashlib.sha256(FLL.read_bytes()).hexdigest(),
            "grid": {"error_expr": "i * 0.001, i = 0..100",
                     "speed_expr": "-0.4 + j * 0.01, j = 0..80",
                     "layout": "outputs[i][j] = change_LOA(error_i, speed_j)"},
            "errors": errors,
            "speeds": speeds,
            "outputs": [grid_out[i * N_SPEED:(i + 1) * N_SPEED] for i in range(N_ERROR)],
            "probes": [{"error": e, "speed": s, "output": o, "note": n}
                       for (e, s, n), o in zip(probes, probe_out, strict=True)],
        }
        if args.pyfuzzylite:
            version, py_out = run_pyfuzzylite(allpts, work)
            diffs = []
            for k, ((e, s), ref, got) in enumerate(zip(allpts, outs, py_out, strict=True)):
                same = (math.isnan(ref) and math.isnan(got)) or abs(ref - got) <= 1e-12
                if not same:
                    where = (f"grid[{k // N_SPEED}][{k % N_SPEED}]" if k < len(points)
                             else f"probe[{k - len(points)}]")
                    diffs.append({"cell": where, "error": e, "speed": s, "fuzzylite_cpp": ref,
                                  "pyfuzzylite": None if math.isnan(got) else got,
                                  "why": near_vertex(e, s) or ["no input near a vertex"]})
            doc["pyfuzzylite_differences"] = {
                "pyfuzzylite_version": version,
                "explanation": "pyfuzzylite 8 compares term vertices strictly; fuzzylite C++ "
                               "treats inputs within 1e-6 of a vertex as on it. Our engine "
                               "follows the C++ oracle (EMICS.md).",
                "count": len(diffs),
                "cells": diffs,
            }
        write_extra(args.out.with_name("fuzzy_golden_extra.json"), work)
    args.out.write_text(json.dumps(doc, indent=1) + "\n")
    print(f"wrote {args.out} ({len(points)} grid cells, {len(probes)} probes)")


if __name__ == "__main__":
    main()
