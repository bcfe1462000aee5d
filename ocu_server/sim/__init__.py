"""ocu_server.sim: the simulated truth (kinematics, collisions, laser, noise, odometry, comms).

Knows nothing about levels of autonomy. Frames: world x right / y up (m), headings rad CCW.
"""

from ocu_server.sim.clock import SimClock
from ocu_server.sim.collision import Body, CollisionWorld, StepResult
from ocu_server.sim.comms import CommsChannel
from ocu_server.sim.kinematics import DiffDrive, RobotState
from ocu_server.sim.laser import Laser, LaserConfig, LaserScan
from ocu_server.sim.limits import RobotLimits
from ocu_server.sim.noise import LaserNoise, NoiseRegionTracker, NoiseTransition
from ocu_server.sim.odometry import Odometry, OdometryNoise

__all__ = [
    "Body",
    "CollisionWorld",
    "CommsChannel",
    "DiffDrive",
    "Laser",
    "LaserConfig",
    "LaserNoise",
    "LaserScan",
    "NoiseRegionTracker",
    "NoiseTransition",
    "Odometry",
    "OdometryNoise",
    "RobotLimits",
    "RobotState",
    "SimClock",
    "StepResult",
]
