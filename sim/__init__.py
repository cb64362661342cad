"""An ArduSub-like vehicle emulator that speaks real MAVLink 2 (pymavlink, ardupilotmega)."""
