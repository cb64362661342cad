"""An ArduSub-like vehicle emulator that speaks real MAVLink 2 (pymavlink, ardupilotmega).

    from sim import Emulator, EmulatorConfig, BatteryConfig, FaultConfig
    emu = Emulator(EmulatorConfig(world=grid_map, lockstep=True))
    await emu.start(["tcp:127.0.0.1:0"]); await emu.advance(10.0); emu.truth; await emu.stop()

See docs/emulator.md.
"""
from .battery import BatteryConfig
from .emulator import MODES, Emulator, EmulatorConfig, Truth
from .faults import FaultConfig
from .mission_server import MissionItem, MissionServerConfig
from .transport import InProcessPeer
from .vehicle import DynamicsConfig

__all__ = ["BatteryConfig", "DynamicsConfig", "Emulator", "EmulatorConfig", "FaultConfig", "InProcessPeer",
           "MODES", "MissionItem", "MissionServerConfig", "Truth"]
