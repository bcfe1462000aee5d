"""Start-up cost of the ``ocu-sim`` command: wall time of whole processes (Python start-up
included) for commands that should feel instant. Target: ``--version`` and ``arenas`` under
0.3 s (each subcommand imports only what it needs).

Plain script: prints, per command, the median wall time and the median CPU time (user + system,
of the child process: steadier than wall time on a shared machine), in ms, and the modules
``--version`` loads.
Run from the repository root: ``PYTHONPATH=. .venv/bin/python benchmarks/bench_cli.py``.
"""

from __future__ import annotations

import resource
import statistics
import subprocess
import sys
import time

COMMANDS = (["--version"], ["arenas"], ["arena", "check", "training"], ["run", "--help"],
            ["serve", "--help"])


def timed(cmd: list[str], repeat: int = 5) -> tuple[float, float]:
    """Median (wall, CPU) seconds of running ``cmd``."""
    walls, cpus = [], []
    for _ in range(repeat):
        r0 = resource.getrusage(resource.RUSAGE_CHILDREN)
        t0 = time.perf_counter()
        subprocess.run(cmd, check=True, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
        walls.append(time.perf_counter() - t0)
        r1 = resource.getrusage(resource.RUSAGE_CHILDREN)
        cpus.append(r1.ru_utime - r0.ru_utime + r1.ru_stime - r0.ru_stime)
    return statistics.median(walls), statistics.median(cpus)


def main() -> None:
    wall, cpu = timed([sys.executable, "-c", "pass"])
    print(f"{'python -c pass (interpreter start-up)':42s} wall {1000 * wall:6.0f} ms  "
          f"CPU {1000 * cpu:6.0f} ms")
    for argv in COMMANDS:
        wall, cpu = timed([sys.executable, "-m", "ocu_server", *argv])
        print(f"{'ocu-sim ' + ' '.join(argv):42s} wall {1000 * wall:6.0f} ms  "
              f"CPU {1000 * cpu:6.0f} ms")
    r = subprocess.run([sys.executable, "-X", "importtime", "-m", "ocu_server", "--version"],
                       capture_output=True, text=True, check=True)
    mods = [line.split("|")[-1].strip() for line in r.stderr.splitlines() if "|" in line]
    print(f"--version imports {len(mods)} modules; heavy ones: "
          + (", ".join(m for m in mods if m.split(".")[0] in
                       ("numpy", "scipy", "fastapi", "pydantic", "matplotlib")) or "none"))


if __name__ == "__main__":
    main()
