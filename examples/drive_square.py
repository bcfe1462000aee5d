"""Drive the robot of a running ocu-sim server around a small square by teleoperation.

Start a server first (``ocu-sim serve``), then::

    python examples/drive_square.py [--url http://127.0.0.1:8000] [--session default] [--side 0.5]

Each side: drive forward at 0.2 m/s for ``side`` metres, then turn 90 degrees left in place at
0.5 rad/s, sending ``teleop`` at 10 Hz (faster than the 0.5 s deadman). Prints the pose after
each side. Uses only :class:`ocu_server.client.OcuClient`.
"""

from __future__ import annotations

import argparse
import asyncio
import math

from ocu_server.client import OcuClient

RATE_HZ = 10.0


async def hold(c: OcuClient, v: float, w: float, seconds: float) -> None:
    """Send the same teleop command at RATE_HZ for ``seconds`` (s)."""
    for _ in range(max(1, round(seconds * RATE_HZ))):
        await c.teleop(v, w)
        await asyncio.sleep(1.0 / RATE_HZ)


async def drive_square(url: str, session: str, side: float, speed: float = 0.2,
                       turn_rate: float = 0.5) -> None:
    async with await OcuClient.connect(url, session) as c:
        if c.role != "driver":
            await c.take_over()
        await c.loa("teleoperation")
        await c.wait_for(lambda m: m.type == "state" and getattr(m, "loa", "") == "teleoperation")
        print(f"connected to {session!r} on {c.hello.arena.name}; rtt {await c.ping() * 1e3:.1f} ms")
        for k in range(4):
            await hold(c, speed, 0.0, side / speed)
            await hold(c, 0.0, turn_rate, (math.pi / 2) / turn_rate)
            s = await c.next_state()
            print(f"side {k + 1}: pose x={s.pose.x:.2f} y={s.pose.y:.2f} "
                  f"theta={math.degrees(s.pose.theta):.0f} deg, collisions {s.collisions}")
        await c.teleop(0.0, 0.0)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__,
                                 formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--url", default="http://127.0.0.1:8000")
    ap.add_argument("--session", default="default")
    ap.add_argument("--side", type=float, default=0.5, help="side length (m)")
    args = ap.parse_args()
    asyncio.run(drive_square(args.url, args.session, args.side))


if __name__ == "__main__":
    main()
