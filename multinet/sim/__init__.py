"""The simulated sidewalk world: generate a world, render its stereo camera, drive it.

Makes the sample workspace and runs the closed-loop evaluation (autonomy %, DAgger data).
See docs/SIMULATOR.md.
"""

from multinet.sim.drive import (
    MOTOR_INDEX,
    STEER_INDEX,
    Episode,
    Policy,
    PolicyError,
    SteppedDrive,
    Tick,
    Trace,
    drive_autonomous,
    drive_expert,
    simulate,
)
from multinet.sim.experts import Expert
from multinet.sim.policies import ConstantPolicy, NoisyExpertPolicy
from multinet.sim.render import Renderer
from multinet.sim.safety import SafetyConfig, SafetyDriver
from multinet.sim.vehicle import DT, FRAME_RATE, LeadCar, Vehicle
from multinet.sim.world import Condition, World, WorldError

__all__ = [
    "DT",
    "FRAME_RATE",
    "MOTOR_INDEX",
    "STEER_INDEX",
    "Condition",
    "ConstantPolicy",
    "Episode",
    "Expert",
    "LeadCar",
    "NoisyExpertPolicy",
    "Policy",
    "PolicyError",
    "Renderer",
    "SafetyConfig",
    "SafetyDriver",
    "SteppedDrive",
    "Tick",
    "Trace",
    "Vehicle",
    "World",
    "WorldError",
    "drive_autonomous",
    "drive_expert",
    "simulate",
]
