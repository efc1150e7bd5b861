"""Attach to a running fleet by its run id and read its truth stream and beacons.

A fleet's iceoryx2 resources live under its own prefix, ``fleet_<run>_`` (SPEC §2), and its
services under ``fleet/<run>/``. The client creates a node with that prefix, opens
``world/truth`` (a slice of ``RobotTruth``, one per robot, behind a ``TruthHeader``) and
``robot/<i>/beacon``, and hands out plain Python objects. Everything read from shared memory is
untrusted: a sample with the wrong schema version or robot count is skipped and counted.
"""

from __future__ import annotations

import ctypes
import math
import os
import time
from dataclasses import dataclass
from typing import Iterator, List, Optional, Tuple

import iceoryx2 as iox2

from .layouts import Beacon as _Beacon
from .layouts import RobotTruth as _RobotTruth
from .layouts import Schema, TruthHeader as _TruthHeader, check, load_schema

__all__ = ["Fleet", "attach", "TruthFrame", "RobotState", "BeaconMsg", "AttachError"]


class AttachError(RuntimeError):
    """The run's services could not be opened (wrong run id, run not started or over)."""


@dataclass(frozen=True)
class RobotState:
    """One robot's true state at a tick."""

    id: int
    x: float
    y: float
    theta: float
    v: float
    omega: float
    light: float
    alive: bool
    estimate: Optional[Tuple[float, float]]
    rejected: int


@dataclass(frozen=True)
class TruthFrame:
    """The world's truth at one tick."""

    tick: int
    t: float
    stamp_ns: int
    robots: List[RobotState]
    min_pair_distance_m: float
    collisions: int
    obstacle_collisions: int
    deadline_misses: int
    final: bool


@dataclass(frozen=True)
class BeaconMsg:
    """A beacon a robot published to its neighbours (what it claims)."""

    robot: int
    tick: int
    stamp_ns: int
    seq: int
    x: float
    y: float
    theta: float
    v: float
    omega: float
    light: float
    estimate: Optional[Tuple[float, float]]


def _config(schema: Schema, run_id: str) -> "iox2.Config":
    cfg = iox2.config.default()
    cfg.global_cfg.prefix = iox2.FileName.new(schema.prefix(run_id))
    # The fleet keeps iceoryx2's root on tmpfs (ipc_types::services::IOX_ROOT).
    cfg.global_cfg.root_path = iox2.Path.new(schema.iceoryx2_root)
    # As the fleet's own processes (ipc_types::services::config): no automatic dead-node scans,
    # which would touch the run's other nodes; the supervisor cleans its run up.
    cfg.global_cfg.node.cleanup_dead_nodes_on_creation = False
    cfg.global_cfg.node.cleanup_dead_nodes_on_destruction = False
    cfg.global_cfg.service.cleanup_dead_nodes_on_open = False
    return cfg


def _open_retrying(open_fn, what: str, timeout: float):
    end = time.monotonic() + timeout
    while True:
        try:
            return open_fn()
        except Exception as e:  # iceoryx2 raises its own error types
            if time.monotonic() >= end:
                raise AttachError(f"cannot open {what}: {e!r}") from None
            time.sleep(0.05)


class Fleet:
    """A live fleet, attached by run id. Use :func:`attach`."""

    def __init__(
        self,
        run_id: str,
        schema: Schema,
        robots: Optional[int] = None,
        beacons: bool = True,
        timeout: float = 30.0,
    ) -> None:
        for cls in (_TruthHeader, _RobotTruth, _Beacon):
            check(cls, schema)
        self.run_id = run_id
        self.schema = schema
        self.rejected = 0
        self._alive = schema.flag("TRUTH_ALIVE", 1)
        self._has_estimate = schema.flag("TRUTH_HAS_ESTIMATE", 2)
        self._final = schema.flag("TRUTH_FINAL", 1)
        self._beacon_estimate = schema.flag("BEACON_HAS_ESTIMATE", 1)
        self._beacon_setup = schema.flag("BEACON_SETUP", 2)
        self._node = (
            iox2.NodeBuilder.new()
            .name(iox2.NodeName.new(f"fleet/{run_id}/client/python-{os.getpid()}"))
            .config(_config(schema, run_id))
            .signal_handling_mode(iox2.SignalHandlingMode.Disabled)
            .create(iox2.ServiceType.Ipc)
        )
        truth_name = iox2.ServiceName.new(f"fleet/{run_id}/world/truth")
        svc = _open_retrying(
            lambda: self._node.service_builder(truth_name)
            .publish_subscribe(iox2.Slice[_RobotTruth])
            .user_header(_TruthHeader)
            .open(),
            f"fleet/{run_id}/world/truth (is run {run_id!r} running?)",
            timeout,
        )
        self._truth = svc.subscriber_builder().create()
        self._listener = None
        try:
            ev = self._node.service_builder(truth_name).event().open()
            self._listener = ev.listener_builder().create()
        except Exception:
            # The run's listener slots are taken: poll instead.
            self._listener = None
        self._beacons: List[object] = []
        self._want_beacons = beacons
        self._robots = robots
        self._pending: List[TruthFrame] = []
        self._timeout = timeout
        if robots is not None and beacons:
            self._open_beacons(robots)

    def _open_beacons(self, n: int) -> None:
        for i in range(n):
            name = iox2.ServiceName.new(f"fleet/{self.run_id}/robot/{i}/beacon")
            svc = _open_retrying(
                lambda: self._node.service_builder(name).publish_subscribe(_Beacon).open(),
                f"fleet/{self.run_id}/robot/{i}/beacon",
                self._timeout,
            )
            self._beacons.append(svc.subscriber_builder().create())

    @property
    def robots(self) -> Optional[int]:
        """The fleet's size, once known (given, or read from the first truth frame)."""
        return self._robots

    def _wait(self, timeout: float) -> None:
        d = iox2.Duration.from_millis(max(1, int(timeout * 1000)))
        if self._listener is not None:
            try:
                self._listener.timed_wait(d)
                return
            except Exception:
                pass
        try:
            self._node.wait(d)
        except Exception:
            time.sleep(timeout)

    def _frame(self, sample) -> Optional[TruthFrame]:
        h = sample.user_header().contents
        payload = sample.payload()
        # The iceoryx2 0.10 Python binding reports a slice's length in bytes, not elements:
        # accept either, and nothing else.
        size = payload.len()
        n = int(h.robots)
        if (
            h.version != self.schema.version
            or n > self.schema.max_robots
            or size not in (n, n * ctypes.sizeof(_RobotTruth))
        ):
            self.rejected += 1
            return None
        robots = []
        for i in range(n):
            r = payload[i]
            if not all(math.isfinite(v) for v in (r.pose[0], r.pose[1], r.pose[2])):
                self.rejected += 1
                return None
            robots.append(
                RobotState(
                    id=i,
                    x=r.pose[0],
                    y=r.pose[1],
                    theta=r.pose[2],
                    v=r.v,
                    omega=r.omega,
                    light=r.light,
                    alive=bool(r.flags & self._alive),
                    estimate=(r.estimate[0], r.estimate[1])
                    if r.flags & self._has_estimate
                    else None,
                    rejected=int(r.rejected),
                )
            )
        return TruthFrame(
            tick=int(h.tick),
            t=float(h.sim_time_s),
            stamp_ns=int(h.stamp_ns),
            robots=robots,
            min_pair_distance_m=float(h.min_pair_distance_m),
            collisions=int(h.collisions),
            obstacle_collisions=int(h.obstacle_collisions),
            deadline_misses=int(h.deadline_misses),
            final=bool(h.flags & self._final),
        )

    def poll_truth(self) -> List[TruthFrame]:
        """Every truth frame waiting now, oldest first (none if nothing came)."""
        out: List[TruthFrame] = []
        while True:
            sample = self._truth.receive()
            if sample is None:
                break
            f = self._frame(sample)
            del sample
            if f is None:
                continue
            if self._robots is None:
                self._robots = len(f.robots)
            out.append(f)
        if self._want_beacons and not self._beacons and self._robots is not None:
            self._open_beacons(self._robots)
        return out

    def poll_beacons(self) -> List[BeaconMsg]:
        """Every beacon waiting now, per robot and oldest first."""
        out: List[BeaconMsg] = []
        for i, sub in enumerate(self._beacons):
            while True:
                sample = sub.receive()
                if sample is None:
                    break
                b = sample.payload().contents
                vals = (*b.pose, *b.velocity, b.light, *b.estimate)
                if (
                    b.version != self.schema.version
                    or b.robot != i
                    or not all(math.isfinite(v) for v in vals)
                ):
                    self.rejected += 1
                    continue
                if b.flags & self._beacon_setup:
                    # A setup probe across hosts, not a reading.
                    del sample
                    continue
                out.append(
                    BeaconMsg(
                        robot=int(b.robot),
                        tick=int(b.tick),
                        stamp_ns=int(b.stamp_ns),
                        seq=int(b.seq),
                        x=b.pose[0],
                        y=b.pose[1],
                        theta=b.pose[2],
                        v=b.velocity[0],
                        omega=b.velocity[1],
                        light=b.light,
                        estimate=(b.estimate[0], b.estimate[1])
                        if b.flags & self._beacon_estimate
                        else None,
                    )
                )
                del sample
        return out

    def truth(self, limit: Optional[int] = None, idle_timeout: float = 5.0) -> Iterator[TruthFrame]:
        """Truth frames as they come, until the final one, `limit` of them, or `idle_timeout`
        seconds without any (the run ended without a final frame)."""
        seen = 0
        last = time.monotonic()
        while limit is None or seen < limit:
            frames = self.poll_truth()
            if not frames:
                if time.monotonic() - last > idle_timeout:
                    return
                self._wait(0.05)
                continue
            last = time.monotonic()
            for f in frames:
                yield f
                seen += 1
                if f.final or (limit is not None and seen >= limit):
                    return

    def close(self) -> None:
        """Leaves the run's shared memory (ports first, then the node)."""
        for s in self._beacons:
            s.delete()
        self._beacons = []
        if self._listener is not None:
            self._listener.delete()
            self._listener = None
        if self._truth is not None:
            self._truth.delete()
            self._truth = None
        self._node = None

    def __enter__(self) -> "Fleet":
        return self

    def __exit__(self, *exc) -> None:
        self.close()


def attach(
    run_id: str,
    schema=None,
    fleet=None,
    robots: Optional[int] = None,
    beacons: bool = True,
    timeout: float = 30.0,
) -> Fleet:
    """Attaches to run `run_id` (``fleet run --run-id ID``; the run prints its id at start).

    The payload layouts are checked against `schema` (a :class:`Schema`, a dict, a JSON file,
    or by default the output of ``fleet schema --json`` of the `fleet` binary: `fleet`, else
    $FLEET_BIN, else the PATH); a mismatch raises :class:`LayoutMismatch`. Waits up to
    `timeout` seconds for the run's services to appear.
    """
    return Fleet(run_id, load_schema(schema, fleet), robots=robots, beacons=beacons, timeout=timeout)
