"""Shared helper for the server benchmarks: a real ``ocu-sim serve`` in a subprocess on a free
loopback port (not a benchmark itself: ``./dev bench`` runs only scripts with a main)."""

from __future__ import annotations

import os
import socket
import subprocess
import sys
import time
from collections.abc import Iterator, Sequence
from contextlib import contextmanager
from pathlib import Path

import httpx

ROOT = Path(__file__).resolve().parent.parent


def free_port() -> int:
    """A free TCP port on 127.0.0.1."""
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        port: int = s.getsockname()[1]
        return port


@contextmanager
def serve(args: Sequence[str] = (), env: dict[str, str] | None = None,
          start_timeout_s: float = 30.0) -> Iterator[tuple[str, subprocess.Popen[bytes]]]:
    """Start ``python -m ocu_server.api.serve --port P --log-level warning *args`` (this checkout
    on PYTHONPATH), wait for ``/api/health`` and yield ``(url, process)``; terminated on exit."""
    port = free_port()
    penv = dict(os.environ, PYTHONPATH=str(ROOT), **(env or {}))
    proc = subprocess.Popen([sys.executable, "-m", "ocu_server.api.serve", "--port", str(port),
                             "--log-level", "warning", *args], env=penv,
                            stdout=subprocess.DEVNULL)
    url = f"http://127.0.0.1:{port}"
    try:
        end = time.monotonic() + start_timeout_s
        while time.monotonic() < end:
            try:
                if httpx.get(url + "/api/health", timeout=1.0).status_code == 200:
                    break
            except httpx.HTTPError:
                pass
            time.sleep(0.1)
        else:
            raise RuntimeError(f"the server did not answer /api/health within {start_timeout_s} s")
        yield url, proc
    finally:
        proc.terminate()
        proc.wait(10)
