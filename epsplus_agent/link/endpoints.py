"""pymavlink connection strings: checked before anything is opened, then opened in a thread.

``tcp:``, ``tcpin:``, ``udpin:``, ``udpout:``, ``udp:`` and serial devices (``/dev/ttyACM0,115200``),
as pymavlink and MAVProxy spell them; anything else is a one-line error naming the string.
"""
from __future__ import annotations

import os
from dataclasses import dataclass

from epsplus_agent.errors import UserError
from epsplus_agent.link.dialect import mavutil
from epsplus_agent.link.errors import LinkError

STREAM_SCHEMES = ("tcp:", "tcpin:")
NET_SCHEMES = ("tcp:", "tcpin:", "udpin:", "udpout:", "udp:")


@dataclass(frozen=True)
class ConnSpec:
    """A parsed connection string: what pymavlink will be asked to open."""

    device: str  # the string handed to mavutil.mavlink_connection
    baud: int
    is_serial: bool

    @property
    def is_stream(self) -> bool:
        return self.device.startswith(STREAM_SCHEMES)


def parse_connection_string(conn_str: str, baud: int | None = None) -> ConnSpec:
    """Validate a pymavlink connection string; anything unknown is a one-line UserError."""
    text = conn_str.strip()
    if not text:
        raise UserError("empty connection string (use e.g. tcp:127.0.0.1:5760 or udpin:0.0.0.0:14550)")
    for scheme in NET_SCHEMES:
        if text.startswith(scheme):
            _check_host_port(conn_str, text[len(scheme):])
            return ConnSpec(text, baud or 115200, False)
    device, _, baud_text = text.partition(",")
    looks_like_device = device.startswith(("/dev/", "COM", "/")) and ":" not in device
    if not looks_like_device:
        scheme = text.split(":", 1)[0] + ":" if ":" in text else text
        raise UserError(
            f"unknown connection string scheme {scheme!r} in {conn_str!r} "
            "(use tcp:, tcpin:, udpin:, udpout:, udp: or a serial device like /dev/ttyACM0,115200)"
        )
    if os.path.isfile(device):
        raise UserError(f"connection {conn_str!r}: {device} is a regular file, not a serial device")
    if baud_text:
        try:
            baud = int(baud_text)
        except ValueError:
            raise UserError(f"connection {conn_str!r}: baud rate {baud_text!r} is not a number") from None
    return ConnSpec(device, baud or 115200, True)


def _check_host_port(conn_str: str, rest: str) -> None:
    host, sep, port = rest.rpartition(":")
    if not sep or not host:
        raise UserError(f"connection {conn_str!r}: expected HOST:PORT after the scheme")
    if not port.isdigit() or not 0 <= int(port) <= 65535:
        raise UserError(f"connection {conn_str!r}: port {port!r} is not a number in 0..65535")


def open_master(spec: ConnSpec, source_system: int, source_component: int):
    """Open the pymavlink connection (blocking; run in a thread) with a one-line error on failure."""
    try:
        master = mavutil.mavlink_connection(spec.device, baud=spec.baud, source_system=source_system,
                                            source_component=source_component, retries=1,
                                            reconnect_delay=0.2, autoreconnect=False)
    except (OSError, ValueError) as exc:
        raise LinkError(f"cannot open {spec.device}: {getattr(exc, 'strerror', None) or exc}") from None
    except Exception as exc:  # pyserial raises its own SerialException
        raise LinkError(f"cannot open {spec.device}: {exc}") from None
    master.mav.robust_parsing = True
    return master
