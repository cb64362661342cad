"""A scripted vehicle and a lossy UDP proxy for the link tests (plus tests of the fixtures themselves).

The scripted vehicle plays ArduSub's side of the protocol with plain pymavlink over a real loopback
socket, message by message, so each test controls exactly what the vehicle does: how it requests
items (legacy MISSION_REQUEST, as ArduSub does), when it re-requests, what it refuses. The proxy
sits between agent and vehicle and drops, duplicates, delays and so reorders datagrams, seeded.
It deliberately does not use the code under test except the dialect module.
"""

from __future__ import annotations

import asyncio
import dataclasses
import random
from dataclasses import dataclass, field

from epsplus_agent import clock
from epsplus_agent.link.ardupilot_items import stored as ardupilot_stored
from epsplus_agent.link.dialect import mavlink
from epsplus_agent.link.signing_keys import signing_now
from epsplus_agent.link.mission_items import MissionItem

GLOBAL_FRAMES = {0, 3, 5, 6, 10, 11}


@dataclass
class PeerConfig:
    request_kind: str = "legacy"  # ArduSub asks with MISSION_REQUEST; "int" for MISSION_REQUEST_INT
    rerequest: float = 1.0  # the vehicle re-requests an item after this silence
    cancel_after: float = 8.0  # and gives up an upload after this silence
    heartbeat_period: float = 1.0
    refuse: int | None = None  # answer every MISSION_COUNT with this MAV_MISSION_RESULT
    legacy_items: bool = False  # answer MISSION_REQUEST_INT with the legacy MISSION_ITEM
    ignore_int_requests: bool = False  # an old vehicle that only knows MISSION_REQUEST
    home: tuple[int, int, float] | None = None  # item 0 reads back as this home (ArduPilot)
    keep_only: int | None = None  # silently store only the first N items, yet ACK ACCEPTED
    drop_command_acks: int = 0  # lose the first N COMMAND_ACKs (to exercise retries)
    mission_current_period: float = 0.5
    signing_key: bytes | None = None
    require_signing: bool = False


class _Writer:
    def __init__(self, send):
        self.write = send


class ScriptedVehicle:
    """The vehicle's side: heartbeats, commands, the mission server. Run on the test's event loop."""

    def __init__(self, config: PeerConfig | None = None, sysid: int = 1, compid: int = 1):
        self.config = config or PeerConfig()
        self.mav = mavlink.MAVLink(_Writer(self._write), srcSystem=sysid, srcComponent=compid)
        self.mav.robust_parsing = True
        self.sysid, self.compid = sysid, compid
        self.mission: list[dict] = []
        self.current = 0
        self.custom_mode = 19  # MANUAL
        self.armed = False
        self.received: list = []  # every decoded message from the agent
        self.rejected = 0  # frames the parser refused (bad CRC, bad signature)
        self.intervals: dict[int, float] = {}
        self._rx: dict | None = None  # upload in progress
        self._transport = None
        self._udp = False
        self._addr = None
        self._tasks: list[asyncio.Task] = []
        if self.config.signing_key:
            self.mav.signing.secret_key = self.config.signing_key
            self.mav.signing.sign_outgoing = True
            self.mav.signing.link_id = 7
            self.mav.signing.timestamp = signing_now()
            self.mav.signing.allow_unsigned_callback = lambda m, i: not self.config.require_signing

    # ---- transports

    async def start_udp(self) -> int:
        loop = asyncio.get_running_loop()
        peer = self

        class Proto(asyncio.DatagramProtocol):
            def datagram_received(self, data, addr):
                peer._addr = addr
                peer.feed(data)

        self._transport, _ = await loop.create_datagram_endpoint(Proto, local_addr=("127.0.0.1", 0))
        self._udp = True
        self._start_tasks()
        return self._transport.get_extra_info("sockname")[1]

    async def start_tcp(self) -> int:
        async def on_client(reader, writer):
            self._transport = writer
            try:
                while data := await reader.read(4096):
                    self.feed(data)
            except (asyncio.CancelledError, ConnectionError):
                pass
            self._transport = None

        self._server = await asyncio.start_server(on_client, "127.0.0.1", 0)
        self._start_tasks()
        return self._server.sockets[0].getsockname()[1]

    def _start_tasks(self) -> None:
        self._tasks += [asyncio.create_task(self._heartbeats()), asyncio.create_task(self._mission_timer()),
                        asyncio.create_task(self._mission_current())]

    async def stop(self) -> None:
        for task in self._tasks:
            task.cancel()
        if getattr(self, "_server", None):
            self._server.close()
            if self._transport is not None:
                self._transport.close()
        elif self._transport is not None:
            self._transport.close()

    def _write(self, buf: bytes) -> None:
        if self._transport is None:
            return
        if self._udp:
            if self._addr is not None:
                self._transport.sendto(bytes(buf), self._addr)
        else:
            self._transport.write(bytes(buf))

    def send_raw(self, data: bytes) -> None:
        self._write(data)

    def send_as(self, sysid: int, msg) -> None:
        """Send a message that claims to come from another system (a second vehicle, a GCS)."""
        other = mavlink.MAVLink(_Writer(self._write), srcSystem=sysid, srcComponent=1)
        other.send(msg)

    # ---- receive

    def feed(self, data: bytes) -> None:
        for msg in self.mav.parse_buffer(data) or []:
            if msg.get_type() == "BAD_DATA":
                self.rejected += 1
                continue
            self.received.append(msg)
            handler = getattr(self, "_on_" + msg.get_type().lower(), None)
            if handler is not None:
                handler(msg)

    def of_type(self, mtype: str) -> list:
        return [m for m in self.received if m.get_type() == mtype]

    # ---- periodic

    async def _heartbeats(self) -> None:
        while True:
            self.send_heartbeat()
            await asyncio.sleep(self.config.heartbeat_period)

    def send_heartbeat(self) -> None:
        base = 0x51 | (0x80 if self.armed else 0)
        self.mav.heartbeat_send(mavlink.MAV_TYPE_SUBMARINE, mavlink.MAV_AUTOPILOT_ARDUPILOTMEGA, base,
                                self.custom_mode, mavlink.MAV_STATE_STANDBY)

    async def _mission_current(self) -> None:
        while True:
            await asyncio.sleep(self.config.mission_current_period)
            self._send_mission_current()

    def _send_mission_current(self) -> None:
        self.mav.mission_current_send(self.current, max(len(self.mission) - 1, 0), 0)

    # ---- commands

    def _on_command_long(self, msg) -> None:
        cmd = msg.command
        result = mavlink.MAV_RESULT_ACCEPTED
        if cmd == mavlink.MAV_CMD_DO_SET_MODE:
            mode = int(msg.param2)
            if mode == 3 and len(self.mission) <= 1:
                result = mavlink.MAV_RESULT_FAILED  # ArduSub: AUTO with an empty mission
            else:
                self.custom_mode = mode
        elif cmd == mavlink.MAV_CMD_COMPONENT_ARM_DISARM:
            self.armed = msg.param1 == 1
        elif cmd == mavlink.MAV_CMD_SET_MESSAGE_INTERVAL:
            self.intervals[int(msg.param1)] = msg.param2
        elif cmd == mavlink.MAV_CMD_DO_SET_MISSION_CURRENT:
            self.current = int(msg.param1)
        else:
            result = mavlink.MAV_RESULT_UNSUPPORTED
        if self.config.drop_command_acks > 0:
            self.config.drop_command_acks -= 1
            return
        self.mav.command_ack_send(cmd, result, 0, 0, msg.get_srcSystem(), msg.get_srcComponent())
        if cmd in (mavlink.MAV_CMD_DO_SET_MODE, mavlink.MAV_CMD_COMPONENT_ARM_DISARM):
            self.send_heartbeat()
        if cmd == mavlink.MAV_CMD_DO_SET_MISSION_CURRENT:
            self._send_mission_current()

    # ---- mission server (ArduPilot's behaviour, see ardusub-notes.md)

    def _ack(self, msg, result: int) -> None:
        self.mav.mission_ack_send(msg.get_srcSystem(), msg.get_srcComponent(), result,
                                  getattr(msg, "mission_type", 0))

    def _on_mission_count(self, msg) -> None:
        src = (msg.get_srcSystem(), msg.get_srcComponent())
        if self.config.refuse is not None:
            self._ack(msg, self.config.refuse)
            return
        if self._rx is not None and self._rx["src"] != src:
            self._ack(msg, mavlink.MAV_MISSION_DENIED)
            return
        if msg.count == 0:
            self.mission = []
            self._rx = None
            self._ack(msg, mavlink.MAV_MISSION_ACCEPTED)
            return
        self._rx = {"src": src, "count": msg.count, "items": [], "msg": msg,
                    "last_rx": clock.now(), "last_req": 0.0}
        self._request(0)

    def _request(self, seq: int) -> None:
        rx = self._rx
        rx["last_req"] = clock.now()
        send = (self.mav.mission_request_send if self.config.request_kind == "legacy"
                else self.mav.mission_request_int_send)
        send(rx["src"][0], rx["src"][1], seq, 0)

    def _on_mission_item_int(self, msg) -> None:
        self._receive_item(msg, int(msg.x), int(msg.y))

    def _on_mission_item(self, msg) -> None:
        scale = 1e7 if msg.frame in GLOBAL_FRAMES else 1e4
        self._receive_item(msg, round(msg.x * scale), round(msg.y * scale))

    def _receive_item(self, msg, x: int, y: int) -> None:
        rx = self._rx
        if rx is None:
            return
        rx["last_rx"] = clock.now()
        if msg.seq != len(rx["items"]):
            self._ack(msg, mavlink.MAV_MISSION_INVALID_SEQUENCE)
            return
        # stored as ArduPilot stores it: the read-back is what ardupilot_items.stored says
        got = MissionItem(msg.seq, msg.frame, msg.command, msg.current, msg.autocontinue, msg.param1, msg.param2,
                          msg.param3, msg.param4, x, y, msg.z, getattr(msg, "mission_type", 0))
        rx["items"].append(dataclasses.asdict(ardupilot_stored(got)))
        if len(rx["items"]) == rx["count"]:
            self.mission = rx["items"][: self.config.keep_only]
            self._rx = None
            self._ack(msg, mavlink.MAV_MISSION_ACCEPTED)
        else:
            self._request(len(rx["items"]))

    async def _mission_timer(self) -> None:
        while True:
            await asyncio.sleep(min(self.config.rerequest, 0.05) / 2)
            rx = self._rx
            if rx is None:
                continue
            now = clock.now()
            if now - rx["last_rx"] > self.config.cancel_after:
                self._rx = None
                self._ack(rx["msg"], mavlink.MAV_MISSION_OPERATION_CANCELLED)
            elif now - rx["last_req"] > self.config.rerequest:
                self._request(len(rx["items"]))

    def _on_mission_request_list(self, msg) -> None:
        if self._rx is not None:
            self._ack(msg, mavlink.MAV_MISSION_DENIED)
            return
        self.mav.mission_count_send(msg.get_srcSystem(), msg.get_srcComponent(), len(self.mission), 0)

    def _stored(self, seq: int) -> dict:
        item = dict(self.mission[seq])
        if seq == 0 and self.config.home is not None:
            item.update(frame=0, x=self.config.home[0], y=self.config.home[1], z=self.config.home[2])
        return item

    def _on_mission_request_int(self, msg) -> None:
        if self.config.ignore_int_requests or msg.seq >= len(self.mission):
            return
        if self.config.legacy_items:
            self._send_legacy_item(msg, self._stored(msg.seq))
            return
        i = self._stored(msg.seq)
        self.mav.mission_item_int_send(msg.get_srcSystem(), msg.get_srcComponent(), i["seq"], i["frame"],
                                       i["command"], i["current"], i["autocontinue"], i["param1"], i["param2"],
                                       i["param3"], i["param4"], i["x"], i["y"], i["z"], i["mission_type"])

    def _on_mission_request(self, msg) -> None:
        if msg.seq < len(self.mission):
            self._send_legacy_item(msg, self._stored(msg.seq))

    def _send_legacy_item(self, msg, i: dict) -> None:
        scale = 1e7 if i["frame"] in GLOBAL_FRAMES else 1e4
        self.mav.mission_item_send(msg.get_srcSystem(), msg.get_srcComponent(), i["seq"], i["frame"],
                                   i["command"], i["current"], i["autocontinue"], i["param1"], i["param2"],
                                   i["param3"], i["param4"], i["x"] / scale, i["y"] / scale, i["z"],
                                   i["mission_type"])

    def _on_mission_clear_all(self, msg) -> None:
        self.mission = []
        self._ack(msg, mavlink.MAV_MISSION_ACCEPTED)

    def _on_mission_set_current(self, msg) -> None:
        if msg.seq < len(self.mission):
            self.current = msg.seq
            self._send_mission_current()


@dataclass
class LossyUdpProxy:
    """Forwards datagrams between the agent and the vehicle, losing, duplicating and delaying them."""

    peer_port: int
    loss: float = 0.0  # each direction
    dup: float = 0.0
    jitter: float = 0.0  # uniform extra delay per datagram, seconds: reorders as a side effect
    seed: int = 0
    from_agent: int = 0  # datagrams taken in from the agent's side, and how many of those it lost
    dropped_from_agent: int = 0
    forwarded: int = 0
    dropped: int = 0
    duplicated: int = 0
    _rng: random.Random = field(init=False)

    async def start(self) -> int:
        """Returns the port the agent should send to (``udpout:127.0.0.1:PORT``)."""
        self._rng = random.Random(self.seed)
        loop = asyncio.get_running_loop()
        proxy = self
        self._agent_addr = None

        class AgentSide(asyncio.DatagramProtocol):
            def datagram_received(self, data, addr):
                proxy._agent_addr = addr
                proxy.from_agent += 1
                if not proxy._forward(data, proxy._vehicle_side, ("127.0.0.1", proxy.peer_port)):
                    proxy.dropped_from_agent += 1

        class VehicleSide(asyncio.DatagramProtocol):
            def datagram_received(self, data, addr):
                if proxy._agent_addr is not None:
                    proxy._forward(data, proxy._agent_side, proxy._agent_addr)

        self._agent_side, _ = await loop.create_datagram_endpoint(AgentSide, local_addr=("127.0.0.1", 0))
        self._vehicle_side, _ = await loop.create_datagram_endpoint(VehicleSide, local_addr=("127.0.0.1", 0))
        return self._agent_side.get_extra_info("sockname")[1]

    def _forward(self, data: bytes, transport, addr) -> bool:
        """Forward ``data`` (or lose it: False)."""
        if self._rng.random() < self.loss:
            self.dropped += 1
            return False
        copies = 2 if self._rng.random() < self.dup else 1
        self.duplicated += copies - 1
        loop = asyncio.get_running_loop()
        for _ in range(copies):
            self.forwarded += 1
            delay = self._rng.uniform(0, self.jitter)
            if delay <= 0:
                transport.sendto(data, addr)
            else:
                loop.call_later(delay, self._send_if_open, transport, data, addr)
        return True

    @staticmethod
    def _send_if_open(transport, data, addr) -> None:
        if not transport.is_closing():
            transport.sendto(data, addr)

    def close(self) -> None:
        self._agent_side.close()
        self._vehicle_side.close()


# ---------------------------------------------------------------- tests of the fixtures


async def _pymavlink_pair(proxy_loss: float = 0.0, **kw):
    vehicle = ScriptedVehicle(PeerConfig(heartbeat_period=0.01))
    port = await vehicle.start_udp()
    proxy = LossyUdpProxy(port, loss=proxy_loss, **kw)
    return vehicle, proxy, await proxy.start()


async def _until(ready, timeout_s: float = 30.0) -> None:
    """Wait until ``ready()``: the proxy and the vehicle go at the machine's pace, so a test waits
    for what they did, with a deadline, never a fixed sleep (0.3 s was too short on a slow machine)."""
    loop = asyncio.get_running_loop()
    end = loop.time() + timeout_s
    while not ready() and loop.time() < end:
        await asyncio.sleep(0.005)


async def test_proxy_without_faults_forwards_every_datagram():
    vehicle, proxy, port = await _pymavlink_pair()
    agent = mavlink.MAVLink(None, srcSystem=240, srcComponent=191)
    loop = asyncio.get_running_loop()
    sent = []
    transport, _ = await loop.create_datagram_endpoint(asyncio.DatagramProtocol, remote_addr=("127.0.0.1", port))
    for i in range(50):
        buf = agent.mission_request_list_encode(1, 1).pack(agent)
        sent.append(buf)
        transport.sendto(buf)
    await _until(lambda: len(vehicle.of_type("MISSION_REQUEST_LIST")) >= 50)
    assert len(vehicle.of_type("MISSION_REQUEST_LIST")) == 50
    assert proxy.dropped == 0
    transport.close()
    proxy.close()
    await vehicle.stop()


async def test_proxy_loses_about_the_asked_fraction():
    vehicle, proxy, port = await _pymavlink_pair(proxy_loss=0.3, seed=3)
    agent = mavlink.MAVLink(None, srcSystem=240, srcComponent=191)
    loop = asyncio.get_running_loop()
    transport, _ = await loop.create_datagram_endpoint(asyncio.DatagramProtocol, remote_addr=("127.0.0.1", port))
    for i in range(1000):
        transport.sendto(agent.mission_request_list_encode(1, 1).pack(agent))
        if i % 20 == 19:  # stay under the socket buffers: only the proxy may lose
            await _until(lambda: proxy.from_agent == i + 1)
    await _until(lambda: len(vehicle.of_type("MISSION_REQUEST_LIST")) >= 1000 - proxy.dropped_from_agent)
    got = len(vehicle.of_type("MISSION_REQUEST_LIST"))
    assert proxy.from_agent == 1000 and got == 1000 - proxy.dropped_from_agent  # lost by the proxy alone
    assert 630 <= got <= 770
    transport.close()
    proxy.close()
    await vehicle.stop()

