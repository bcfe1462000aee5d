"""Drive the robot of a running ocu-sim server around a small square by teleoperation.

Start a server first (``ocu-sim serve``), then::

    python examples/drive_square.py [--url http://127.0.0.1:8000] [--arena training] [--side 0.5]

By default it creates its own session (``POST /api/sessions``) on the open ``training`` arena;
``--session default`` drives the server's default session instead (taking over the lease).

Each side: drive forward at 0.2 m/s for ``side`` metres, then turn 90 degrees right (clockwise)
in place at 0.5 rad/s, sending ``teleop`` at 10 Hz (faster than the 0.5 s deadman). Prints the
pose after each side. Uses only :class:`ocu_server.client.OcuClient`.
"""

from __future__ import annotations

import argparse
import asyncio
import json
import math
import urllib.request

from ocu_server.client import OcuClient

RATE_HZ = 10.0


async def hold(c: OcuClient, v: float, w: float, seconds: float) -> None:
    """Send the same teleop command at RATE_HZ for ``seconds`` (s)."""
    for _ in range(max(1, round(seconds * RATE_HZ))):
        await c.teleop(v, w)
        await asyncio.sleep(1.0 / RATE_HZ)


async def drive_square(url: str, session: str, side: float, speed: float = 0.2,
                       turn_rate: float = -0.5) -> None:
    async with await OcuClient.connect(url, session) as c:
        if c.role != "driver":
            await c.take_over()
        await c.loa("teleoperation")
        await c.wait_for(lambda m: getattr(m, "loa", "") == "teleoperation")
        rtt_ms = await c.ping() * 1e3
        print(f"connected to {session!r} on {c.hello.arena.name}; rtt {rtt_ms:.1f} ms")
        for k in range(4):
            await hold(c, speed, 0.0, side / speed)
            await hold(c, 0.0, turn_rate, (math.pi / 2) / abs(turn_rate))
            c.drain()  # skip the queued frames: we want the robot's pose now
            s = await c.next_state()
            print(f"side {k + 1}: pose x={s.pose.x:.2f} y={s.pose.y:.2f} "
                  f"theta={math.degrees(s.pose.theta):.0f} deg, collisions {s.collisions}")
        await c.teleop(0.0, 0.0)


def create_session(url: str, arena: str) -> str:
    """``POST /api/sessions`` (stdlib only); returns the new session id."""
    body = json.dumps({"arena": arena, "mode": "hi"}).encode()
    req = urllib.request.Request(f"{url.rstrip('/')}/api/sessions", data=body,
                                 headers={"Content-Type": "application/json"})
    with urllib.request.urlopen(req, timeout=30) as r:
        sid: str = json.load(r)["id"]
    return sid


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__,
                                 formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--url", default="http://127.0.0.1:8000")
    ap.add_argument("--session", default=None, help="join this session instead of creating one")
    ap.add_argument("--arena", default="training", help="arena of the new session")
    ap.add_argument("--side", type=float, default=0.5, help="side length (m)")
    args = ap.parse_args()
    session = args.session or create_session(args.url, args.arena)
    asyncio.run(drive_square(args.url, session, args.side))


if __name__ == "__main__":
    main()
