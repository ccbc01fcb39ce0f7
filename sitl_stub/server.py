"""The SITL server: the I/O loop around a Simulation (UDP MAVLink link, Zenoh camera, clock).

The link is the companion's own UDP transport (:mod:`companion.mavlink.transport`, the one URL
grammar of both ends): ``udpout:HOST:PORT`` sends to a client listening there (replies come back
to our ephemeral port), ``udpin:HOST:PORT`` binds there and answers whoever spoke last,
``udpbcast:HOST:PORT`` broadcasts until someone answers, then answers whoever spoke last.

Time: the simulation advances in fixed ``physics_dt_s`` steps so that simulated time runs
``speedup`` times faster than the wall clock (1 = real time). Between steps the loop waits in
``select`` on the MAVLink socket, so commands are handled as they arrive. If the machine
cannot keep up (or the process is descheduled), the simulation falls behind; it catches up
by at most ``SitlConfig.max_catchup_s`` of simulated time, beyond that the clock is
re-anchored (a *slip*, counted): simulated time then pauses rather than jumping ahead in a
burst the client could not react to, so a client that follows vehicle time never sees its
control period stretched by more than that. The loop sleeps at least ``MIN_SLEEP_S`` between
wake-ups (an incoming datagram wakes it at once), so at a high speedup the few steps due in
that time run together rather than one wake-up each. ``status()`` reports the speedup
actually achieved.

Datagrams: the frames of one physics step (its telemetry), and the replies to one incoming
datagram, go out together, as many whole frames per datagram as fit ``DATAGRAM_BYTES``, as PX4
(its network buffer, sent once per loop) and ArduPilot (whole packets per UDP write) send them;
every MAVLink parser reads a datagram frame by frame.

In-process use (tests, the demo)::

    with SitlServer(SitlConfig(mavlink="udpout:127.0.0.1:14540")) as server:
        ...                      # server.status().vehicle, .mode, .armed, counters
"""

from __future__ import annotations

import math
import select
import threading
import time
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Any

from companion.core.detections import DetectionMessage, detections_key, encode
from companion.core.sensor import SensorModel
from companion.mavlink.transport import UdpTransport, parse_url
from companion.net.zenoh_session import ZenohSecurity
from companion.worlds import World
from sitl_stub.battery import BatteryState
from sitl_stub.config import SitlConfig, camera_security
from sitl_stub.dynamics import VehicleState
from sitl_stub.simulation import Simulation

STUB_KINDS = "expected udpout:HOST:PORT, udpin:HOST:PORT or udpbcast:HOST:PORT"


def open_vehicle_link(url: str) -> UdpTransport:
    """The vehicle's UDP socket for a connection URL: ValueError naming the URL when it is malformed
    or not UDP, LinkOpenError (an OSError) when the OS refuses it (port in use...)."""
    parsed = parse_url(url)
    if not parsed.datagram:
        raise ValueError(f"MAVLink connection {url!r}: the SITL stub speaks UDP only; {STUB_KINDS}")
    return UdpTransport.open_blocking(parsed)


# the shortest wait between physics steps, wall s (input ends it early); the steps due meanwhile
# run on waking, so at --speedup 50 about six steps share one wake-up
MIN_SLEEP_S = 0.0005
# the most bytes of frames put in one datagram: the UDP payload of a 1500-byte Ethernet frame, so
# a batch is never fragmented (a MAVLink 2 frame is at most 280 bytes)
DATAGRAM_BYTES = 1472


def datagrams(frames: list[bytes], limit: int = DATAGRAM_BYTES) -> list[bytes]:
    """Whole frames joined in order into as few datagrams of at most limit bytes as they go (a
    longer frame alone)."""
    if len(frames) == 1:
        return frames
    out: list[bytes] = []
    batch: list[bytes] = []
    size = 0
    for frame in frames:
        if batch and size + len(frame) > limit:
            out.append(b"".join(batch))
            batch, size = [], 0
        batch.append(frame)
        size += len(frame)
    if batch:
        out.append(b"".join(batch))
    return out


@dataclass(frozen=True)
class ServerStatus:
    """A consistent-enough view of the running simulation (copied, safe to keep).

    Attributes:
        t_s: simulated time, s. wall_s: wall time since start, s.
        achieved_speedup: simulated / wall seconds since start. slips: clock re-anchorings.
        slipped_s: simulated seconds lost to slips. vehicle/battery: true states.
        mode / armed / failsafe / landed_state: autopilot state.
        link / protocol: counter dicts. camera_frames / camera_skipped / detections_published.
        mission: the mission protocol's counters, the stored list sizes ("mission", "fence",
            "rally") and the current item. fence_breaches: geofence breaches so far.
    """

    t_s: float
    wall_s: float
    achieved_speedup: float
    slips: int
    slipped_s: float
    vehicle: VehicleState
    battery: BatteryState
    mode: str
    armed: bool
    failsafe: str
    landed_state: int
    link: dict[str, int]
    protocol: dict[str, Any]
    camera_frames: int
    camera_skipped: int
    detections_published: int
    mission: dict[str, Any] = field(default_factory=dict)
    fence_breaches: int = 0


def _copy(d: dict[Any, Any]) -> dict[Any, Any]:
    """A copy of a dict the simulation thread may be adding keys to right now."""
    for _ in range(100):
        try:
            return dict(d)
        except RuntimeError:  # changed size during iteration: try again
            continue
    return {}


class SimClock:
    """Which simulated time the loop should have reached at a wall time (pure: times passed in).

    Simulated time runs ``speedup`` times the wall clock from an anchor. A loop that has
    fallen more than ``max_catchup_s`` behind catches up only that much: the rest is dropped
    by moving the anchor (a slip), so simulated time pauses instead of jumping ahead.
    """

    def __init__(self, speedup: float, max_catchup_s: float, wall_s: float, sim_s: float = 0.0) -> None:
        if not (speedup > 0 and max_catchup_s > 0):
            raise ValueError(
                f"SimClock needs speedup > 0 and max_catchup_s > 0, got {speedup}, {max_catchup_s}"
            )
        self.speedup, self.max_catchup_s = speedup, max_catchup_s
        self.anchor = (wall_s, sim_s)
        self.slips, self.slipped_s = 0, 0.0

    def target(self, wall_s: float, sim_s: float) -> float:
        """Simulated time to step up to at wall_s, the simulation being at sim_s."""
        w0, s0 = self.anchor
        t = s0 + self.speedup * (wall_s - w0)
        if t - sim_s > self.max_catchup_s:
            self.slips += 1
            self.slipped_s += t - sim_s - self.max_catchup_s
            t = sim_s + self.max_catchup_s
            self.anchor = (wall_s, t)
        return t

    def wall_due(self, sim_s: float) -> float:
        """Wall time at which simulated time sim_s is due."""
        w0, s0 = self.anchor
        return w0 + (sim_s - s0) / self.speedup


class DetectionPublisher:
    """Publishes detection messages on a Zenoh session it owns (closed by close())."""

    def __init__(
        self, listen: tuple[str, ...], connect: tuple[str, ...], vehicle_id: str,
        security: ZenohSecurity | None = None,
    ) -> None:
        from companion.net.zenoh_session import open_session

        self.key = detections_key(vehicle_id)
        self.session = open_session(listen, connect, security=security)
        try:
            self.publisher = self.session.declare_publisher(self.key)
        except Exception:
            self.session.close()
            raise
        self.published = 0

    def publish(self, msg: DetectionMessage) -> None:
        self.publisher.put(encode(msg))
        self.published += 1

    def close(self) -> None:
        try:
            self.publisher.undeclare()
        finally:
            self.session.close()


class SitlServer:
    """Runs a Simulation against a UDP MAVLink link and, with a world, a Zenoh camera."""

    def __init__(
        self,
        config: SitlConfig,
        world: World | None = None,
        sensor: SensorModel | None = None,
        true_sensor: SensorModel | None = None,
        signing_key: bytes | None = None,
    ) -> None:
        self.config = config
        self.sim = Simulation(config, world, sensor, true_sensor, signing_key)
        self.link = open_vehicle_link(config.mavlink)
        self.publisher: DetectionPublisher | None = None
        self._stop = threading.Event()
        self._thread: threading.Thread | None = None
        self._wall_start = time.monotonic()
        self.clock = SimClock(config.speedup, config.max_catchup_s, self._wall_start)
        self.error: BaseException | None = None
        if world is not None and (config.zenoh_listen or config.zenoh_connect):
            try:
                self.publisher = DetectionPublisher(
                    config.zenoh_listen, config.zenoh_connect, config.vehicle_id, camera_security(config)
                )
            except Exception:
                self.link.close()
                raise

    # ----------------------------------------------------------------- lifecycle
    def start(self) -> SitlServer:
        """Run the loop in a daemon thread; returns self."""
        if self._thread is not None:
            raise RuntimeError("SitlServer already started")
        self._thread = threading.Thread(target=self._run_guarded, name="sitl-stub", daemon=True)
        self._thread.start()
        return self

    def _run_guarded(self) -> None:
        try:
            self.run()
        except BaseException as exc:  # surfaced through .error and stop()
            self.error = exc

    def stop(self, timeout_s: float = 5.0) -> None:
        """Stop the loop, join the thread, close the socket and the Zenoh session."""
        self._stop.set()
        if self._thread is not None:
            self._thread.join(timeout_s)
        self.close()

    def close(self) -> None:
        self.link.close()
        if self.publisher is not None:
            publisher, self.publisher = self.publisher, None
            publisher.close()

    def request_stop(self) -> None:
        """Ask the loop to end (safe from a signal handler or another thread)."""
        self._stop.set()

    def __enter__(self) -> SitlServer:
        return self.start()

    def __exit__(self, *exc: object) -> None:
        self.stop()

    # ----------------------------------------------------------------- the loop
    def run(
        self,
        until_sim_s: float = math.inf,
        every_wall_s: float = 0.0,
        on_tick: Callable[[], None] | None = None,
    ) -> None:
        """The blocking loop, until request_stop() / stop() or simulated time until_sim_s.

        on_tick, if given, is called from the loop every every_wall_s wall seconds (status lines).
        """
        dt = self.config.physics_dt_s
        self._wall_start = time.monotonic()
        self.clock = SimClock(self.config.speedup, self.config.max_catchup_s, self._wall_start, self.sim.t_s)
        next_tick = self._wall_start + every_wall_s
        sim, stopped, poll_input, step_once = self.sim, self._stop.is_set, self._poll_input, self._step_once
        pending = self.link.pending
        while not stopped() and sim.t_s < until_sim_s:
            now = time.monotonic()
            if on_tick is not None and now >= next_tick:
                on_tick()
                next_tick = max(next_tick + every_wall_s, now)
            target = min(self.clock.target(now, sim.t_s), until_sim_s) + 1e-9
            while sim.t_s + dt <= target and not stopped():  # (names bound once: per physics step)
                if pending():
                    poll_input()
                step_once()
            wait_s = self.clock.wall_due(sim.t_s + dt) - time.monotonic()
            if wait_s > 0:
                # at least MIN_SLEEP_S (unless a datagram comes): at a high speedup a step is due
                # every few tens of microseconds, and a wake-up per step costs more than the step
                sleep_s = min(max(wait_s, MIN_SLEEP_S), 0.05)
                readable, _, _ = select.select([self.link], [], [], sleep_s)
                if readable:
                    poll_input()

    def _poll_input(self) -> None:
        link = self.link
        for datagram, sender in link.read():
            if sender is not None:
                link.set_peer(sender)  # udpin / udpbcast: answer whoever spoke last
            replies = self.sim.receive(datagram)
            if replies:
                self._send(replies)

    def _send(self, frames: list[bytes]) -> None:
        """Send frames, batched (see the module docstring); send_errors counts the writes refused."""
        link = self.link
        for datagram in datagrams(frames):
            if not link.write(datagram) and link.peer is not None:
                self.sim.codec.counters.send_errors += 1

    def _step_once(self) -> None:
        frames, detections = self.sim.step()
        if frames:
            self._send(frames)
        if detections and self.publisher is not None:
            for msg in detections:
                self.publisher.publish(msg)

    # ----------------------------------------------------------------- views
    @property
    def mavlink_address(self) -> tuple[str, int]:
        """(host, port) of the vehicle's own UDP socket."""
        return self.link.local_address

    def status(self) -> ServerStatus:
        sim = self.sim
        ap = sim.autopilot
        wall = time.monotonic() - self._wall_start
        proto = _copy(vars(sim.protocol.counters))
        proto["commands_by_result"] = _copy(sim.protocol.counters.commands_by_result)
        proto["unhandled_by_type"] = _copy(sim.protocol.counters.unhandled_by_type)
        return ServerStatus(
            t_s=sim.t_s,
            wall_s=wall,
            achieved_speedup=sim.t_s / wall if wall > 0 else 0.0,
            slips=self.clock.slips,
            slipped_s=self.clock.slipped_s,
            vehicle=sim.vehicle,
            battery=sim.battery,
            mode=ap.mode.name,
            armed=ap.armed,
            failsafe=ap.failsafe.value,
            landed_state=int(ap.landed_state()),
            link=sim.codec.counters.as_dict(),
            protocol=proto,
            camera_frames=sim.camera_frames,
            camera_skipped=sim.camera_skipped,
            detections_published=self.publisher.published if self.publisher is not None else 0,
            mission=self._mission_view(),
            fence_breaches=ap.fence_breaches,
        )

    def _mission_view(self) -> dict[str, Any]:
        service = self.sim.protocol.mission
        view: dict[str, Any] = _copy(vars(service.counters))
        view["by_result"] = _copy(service.counters.by_result)
        for kind, name in ((0, "mission"), (1, "fence"), (2, "rally")):
            view[name] = len(service.lists.get(kind, ()))
        view["current"] = service.current_seq
        return view
