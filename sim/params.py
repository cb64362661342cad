"""A handful of ArduSub parameters, so ground stations can fetch a list and tune the basics."""
from __future__ import annotations

from dataclasses import dataclass, field


@dataclass
class Params:
    values: dict[str, float] = field(default_factory=dict)

    @classmethod
    def for_vehicle(cls, wpnav_speed: float, acceptance_m: float, accel: float,
                    capacity_wh: float, nominal_v: float) -> "Params":
        return cls({
            "SYSID_THISMAV": 1.0,
            "WPNAV_SPEED": wpnav_speed * 100.0,  # cm/s
            "WPNAV_RADIUS": acceptance_m * 100.0,  # cm
            "WPNAV_ACCEL": accel * 100.0,  # cm/s/s
            "BATT_CAPACITY": round(capacity_wh / nominal_v * 1000.0),  # mAh
            "BATT_FS_LOW_ACT": 0.0,
            "FS_GCS_ENABLE": 0.0,
            "FS_PILOT_INPUT": 0.0,
        })

    @property
    def names(self) -> list[str]:
        return list(self.values)

    def index(self, name: str) -> int:
        return self.names.index(name)
