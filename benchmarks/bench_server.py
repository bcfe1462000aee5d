"""Per-call cost of the server's hot paths (median of repeated timings, microseconds).

- ``Trial.step`` + ``snapshot`` on sim_maze (teleoperation, no goal), per tick;
- encoding one ``state`` frame (with a 271-beam scan) to JSON;
- parsing + validating one client ``teleop`` message;
- decoding one ``state`` frame in the client (``SERVER_MESSAGE.validate_json``).
"""

from __future__ import annotations

import statistics
import sys
import time
from collections.abc import Callable
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent.parent))

from ocu_server.api.encode import path_msg, scan_msg, state_message
from ocu_server.api.protocol import SERVER_MESSAGE, parse_client_message
from ocu_server.arena import load_arena
from ocu_server.geometry import Twist2D
from ocu_server.trial import Trial, TrialConfig
from ocu_server.trial.types import OperatorInput


def median_us(fn: Callable[[], object], n: int = 2000, repeat: int = 5) -> float:
    runs = []
    for _ in range(repeat):
        t0 = time.perf_counter()
        for _ in range(n):
            fn()
        runs.append((time.perf_counter() - t0) / n * 1e6)
    return statistics.median(runs)


def main() -> None:
    trial = Trial(load_arena("sim_maze"), TrialConfig(mode="hi"), seed=0)
    inp = OperatorInput(teleop=Twist2D(0.0, 0.3))

    def tick() -> None:
        trial.step(inp)
        trial.snapshot()

    print(f"Trial.step + snapshot      {median_us(tick, n=400):8.1f} us/tick")
    s = trial.snapshot()
    scan = s.scan
    assert scan is not None

    def encode() -> str:
        msg = state_message(s, scan_msg(scan, 271), path_msg(s.path, s.path_version), 7)
        return msg.model_dump_json()

    frame = encode()
    print(f"encode state frame         {median_us(encode):8.1f} us ({len(frame)} bytes)")
    text = '{"type": "teleop", "v": 0.2, "w": -0.1, "seq": 7}'
    print(f"parse teleop               {median_us(lambda: parse_client_message(text)):8.1f} us")
    decode = median_us(lambda: SERVER_MESSAGE.validate_json(frame))
    print(f"client decode state frame  {decode:8.1f} us")


if __name__ == "__main__":
    main()
