"""Read a running fuzzyloop loop from Python over iceoryx2 (its own Python bindings).

The wire contract this mirrors is docs/interop.md: service names ``fuzzyloop/<instance>/...``,
iceoryx2 type names ``fuzzyloop/<Type>/v2[/n<N>]``, the ``#[repr(C)]`` layouts below, the QoS a
client must request, and the private iceoryx2 domain of the user who runs the loop (root
directory and shared-memory prefix). A test (tests/interop.rs) runs this module against a real
loop and compares what it received with the loop's own log.

    import fuzzyloop_client as fl
    with fl.Client("fuzzyloop", dof=1) as c:
        for kind, sample in c.samples(timeout=5.0):
            print(kind, sample.header.seq)

A finished run's log: ``fl.read_run("runs/latest")`` (numpy arrays, or a pandas DataFrame when
pandas is installed; units in ``.units`` / ``.attrs["units"]``).

Only subscribers: a client never publishes, so it cannot disturb the loop (one subscriber
more of the ``max_subscribers`` = 8 each stream allows).
"""

from __future__ import annotations

import ctypes
import json
import math
import os
import subprocess
import time
from dataclasses import dataclass
from typing import Dict, Iterator, Optional, Tuple, Type

# A run's log file as numpy arrays / a pandas DataFrame (numpy is imported on first use, so
# the live client needs nothing but iceoryx2).
from .run import RunLog, columns, read_run, segments  # noqa: F401

#: docs/interop.md "Samples": bumped with every layout change; part of each type name.
SAMPLE_VERSION = 2
#: docs/interop.md "QoS" (crates/ipc `qos`): what the loop creates its services with.
MAX_PUBLISHERS = 1
MAX_SUBSCRIBERS = 8
MAX_NODES = 16
MAX_BORROWED_SAMPLES = 2
HISTORY_SIZE = 0
STATUS_BUFFER = 4
#: ``STATE_FLAG_END_OF_RUN``: the plant's last period.
STATE_FLAG_END_OF_RUN = 512
IPC_ROOT_ENV = "FUZZYLOOP_IPC_ROOT"

STATE_FLAGS = {
    "COMMAND_MISSED": 1,
    "SAFE_STATE": 2,
    "DRIVE_LIMITED": 4,
    "COMMAND_REFUSED": 8,
    "SUBSTEP_BUDGET": 16,
    "PLANT_FAULT": 32,
    "VELOCITY_NOT_SENT": 64,
    "SENSOR_MODEL": 128,
    "FOREIGN_COMMAND": 256,
    "END_OF_RUN": 512,
    "TICK_OVERDUE": 1024,
}
COMMAND_FLAGS = {
    "SATURATED": 1,
    "OVER_GAIN_LIMIT": 2,
    "SAFE_ANSWER": 4,
    "ADAPTATION_FROZEN": 8,
    "EXTERNAL_LAW": 16,
}


class SampleHeader(ctypes.Structure):
    _fields_ = [
        ("version", ctypes.c_uint32),
        ("dof", ctypes.c_uint32),
        ("seq", ctypes.c_uint64),
        ("t_publish_ns", ctypes.c_uint64),
    ]


_STATE_CACHE: Dict[int, type] = {}
_COMMAND_CACHE: Dict[int, type] = {}


def state_sample(n: int) -> Type[ctypes.Structure]:
    """The ctypes mirror of ``StateSample<n>`` (docs/interop.md "state")."""
    if n not in _STATE_CACHE:
        f64n = ctypes.c_double * n

        class StateSample(ctypes.Structure):
            _fields_ = [
                ("header", SampleHeader),
                ("t_tick_ns", ctypes.c_uint64),
                ("t_wake_ns", ctypes.c_uint64),
                ("position", f64n),
                ("velocity", f64n),
                ("friction", f64n),
                ("applied_command", f64n),
                ("true_position", f64n),
                ("true_velocity", f64n),
                ("flags", ctypes.c_uint32),
                ("reserved", ctypes.c_uint32),
                ("misses_total", ctypes.c_uint64),
                ("compute_ns", ctypes.c_uint64),
            ]

            @staticmethod
            def type_name() -> str:
                return f"fuzzyloop/StateSample/v{SAMPLE_VERSION}/n{n}"

        StateSample.__name__ = f"StateSample{n}"
        _STATE_CACHE[n] = StateSample
    return _STATE_CACHE[n]


def command_sample(n: int) -> Type[ctypes.Structure]:
    """The ctypes mirror of ``CommandSample<n>`` (docs/interop.md "command")."""
    if n not in _COMMAND_CACHE:
        f64n = ctypes.c_double * n

        class CommandSample(ctypes.Structure):
            _fields_ = [
                ("header", SampleHeader),
                ("t_state_publish_ns", ctypes.c_uint64),
                ("t_receive_ns", ctypes.c_uint64),
                ("compute_ns", ctypes.c_uint64),
                ("publish_index", ctypes.c_uint64),
                ("command", f64n),
                ("desired_position", f64n),
                ("desired_velocity", f64n),
                ("filtered_error", f64n),
                ("compensation", f64n),
                ("robust_weight_term", f64n),
                ("robust_approximation_term", f64n),
                ("weight_bound_estimate", ctypes.c_double),
                ("approximation_bound_estimate", ctypes.c_double),
                ("effective_gain", ctypes.c_double),
                ("gain_limit", ctypes.c_double),
                ("flags", ctypes.c_uint32),
                ("skipped_states", ctypes.c_uint32),
            ]

            @staticmethod
            def type_name() -> str:
                return f"fuzzyloop/CommandSample/v{SAMPLE_VERSION}/n{n}"

        CommandSample.__name__ = f"CommandSample{n}"
        _COMMAND_CACHE[n] = CommandSample
    return _COMMAND_CACHE[n]


COARSE_BUCKETS = 20 * 8


class CoarseHistogram(ctypes.Structure):
    """Latency histogram, 8 buckets per octave from 1 us (docs/interop.md "status")."""

    _fields_ = [
        ("below", ctypes.c_uint64),
        ("buckets", ctypes.c_uint64 * COARSE_BUCKETS),
        ("above", ctypes.c_uint64),
        ("max_ns", ctypes.c_uint64),
    ]


class LoopStatus(ctypes.Structure):
    """Live counters the plant publishes a few times a second (the same for every n)."""

    _fields_ = [
        ("header", SampleHeader),
        ("ticks", ctypes.c_uint64),
        ("misses", ctypes.c_uint64),
        ("safe_state", ctypes.c_uint64),
        ("safe_state_entries", ctypes.c_uint64),
        ("refused_commands", ctypes.c_uint64),
        ("drive_limited_periods", ctypes.c_uint64),
        ("substep_budget_periods", ctypes.c_uint64),
        ("planned_ticks", ctypes.c_uint64),
        ("response", CoarseHistogram),
        ("wakeup", CoarseHistogram),
    ]

    @staticmethod
    def type_name() -> str:
        return f"fuzzyloop/LoopStatus/v{SAMPLE_VERSION}"


def fnv1a32(data: bytes) -> int:
    h = 0x811C9DC5
    for b in data:
        h = ((h ^ b) * 0x01000193) & 0xFFFFFFFF
    return h


@dataclass
class Domain:
    """The iceoryx2 domain of a user's loops: ``global.root_path`` and ``global.prefix``."""

    root_path: str
    prefix: str

    @staticmethod
    def from_env() -> "Domain":
        """As the loop computes it (docs/interop.md "Domain"): ``$FUZZYLOOP_IPC_ROOT`` or
        ``/tmp/fuzzyloop-<euid>``; prefix ``fl<owner uid>x<fnv1a32(root) as 8 hex>_``."""
        root = os.environ.get(IPC_ROOT_ENV) or f"/tmp/fuzzyloop-{os.geteuid()}"
        try:
            owner = os.stat(root).st_uid
        except OSError as e:
            raise RuntimeError(
                f"iceoryx2 root {root} of the fuzzyloop domain: {e}; is a loop running as this "
                f"user (or set {IPC_ROOT_ENV} as the loop has it)?"
            ) from e
        tag = fnv1a32(os.fsencode(root))
        return Domain(
            root_path=root if root.endswith("/") else root + "/",
            prefix=f"fl{owner}x{tag:08x}_",
        )

    @staticmethod
    def from_contract(contract: dict) -> "Domain":
        """From the JSON of ``fuzzyloop interop``."""
        ice = contract["iceoryx2"]
        return Domain(root_path=ice["global.root_path"], prefix=ice["global.prefix"])

    @staticmethod
    def from_fuzzyloop(instance: str = "fuzzyloop", exe: str = "fuzzyloop") -> "Domain":
        """Ask the executable (``fuzzyloop interop``) instead of recomputing the prefix."""
        out = subprocess.run(
            [exe, "interop", "--instance", instance], check=True, capture_output=True, text=True
        )
        return Domain.from_contract(json.loads(out.stdout))

    def config(self):
        import iceoryx2 as iox2

        cfg = iox2.config.default()
        g = cfg.global_cfg
        g.root_path = iox2.Path.new(self.root_path)
        g.prefix = iox2.FileName.new(self.prefix)
        return cfg


def _iox2():
    try:
        import iceoryx2 as iox2
    except ImportError as e:  # the message a user (and the test) needs
        raise ImportError(
            "the iceoryx2 Python bindings are missing: python3 -m pip install iceoryx2==0.10.0"
        ) from e
    return iox2


def copy_payload(sample, t: Type[ctypes.Structure]) -> ctypes.Structure:
    """A copy of the sample's payload (the shared-memory sample is released right after)."""
    return t.from_buffer_copy(ctypes.string_at(sample.payload_ptr, ctypes.sizeof(t)))


class Client:
    """Subscribers to the state, command and (optionally) status streams of one instance."""

    def __init__(
        self,
        instance: str = "fuzzyloop",
        dof: int = 1,
        domain: Optional[Domain] = None,
        open_timeout: float = 10.0,
        status: bool = False,
        node_name: Optional[str] = None,
    ):
        iox2 = _iox2()
        iox2.set_log_level(iox2.LogLevel.Error)
        self.instance = instance
        self.dof = dof
        self.domain = domain or Domain.from_env()
        self.State = state_sample(dof)
        self.Command = command_sample(dof)
        cfg = self.domain.config()
        name = node_name or f"fuzzyloop.{instance}.client-py-{os.getpid()}"
        self.node = (
            iox2.NodeBuilder.new()
            .name(iox2.NodeName.new(name))
            .config(cfg)
            .signal_handling_mode(iox2.SignalHandlingMode.Disabled)
            .create(iox2.ServiceType.Ipc)
        )
        deadline = time.monotonic() + open_timeout
        # Commands first: then the command answering every state received is received too.
        self.command = self._subscriber("command", self.Command, str(dof), deadline)
        self.state = self._subscriber("state", self.State, str(dof), deadline)
        self.status = (
            self._subscriber("status", LoopStatus, "0", deadline) if status else None
        )

    def _subscriber(self, what: str, t, dof: str, deadline: float):
        """Open (never create: the loop creates its services with its build's attributes)
        ``fuzzyloop/<instance>/<what>``, retrying until it exists or ``deadline``."""
        iox2 = _iox2()
        name = iox2.ServiceName.new(f"fuzzyloop/{self.instance}/{what}")
        verifier = (
            iox2.AttributeVerifier.new()
            .require(iox2.AttributeKey.new("fuzzyloop.dof"), iox2.AttributeValue.new(dof))
            .require(
                iox2.AttributeKey.new("fuzzyloop.version"),
                iox2.AttributeValue.new(str(SAMPLE_VERSION)),
            )
        )
        while True:
            try:
                service = (
                    self.node.service_builder(name)
                    .publish_subscribe(t)
                    .enable_safe_overflow(True)
                    .history_size(HISTORY_SIZE)
                    .subscriber_max_borrowed_samples(MAX_BORROWED_SAMPLES)
                    # "at least": the loop's bound is ipc.logger_buffer; read it below.
                    .subscriber_max_buffer_size(1)
                    .max_publishers(MAX_PUBLISHERS)
                    .max_subscribers(MAX_SUBSCRIBERS)
                    .max_nodes(MAX_NODES)
                    .open_with_attributes(verifier)
                )
                break
            except iox2.PublishSubscribeOpenError as e:
                if "DoesNotExist" not in repr(e) or time.monotonic() > deadline:
                    raise RuntimeError(
                        f"cannot open fuzzyloop/{self.instance}/{what} in {self.domain}: {e!r} "
                        f"(DoesNotExist: no loop of that instance in this domain; "
                        f"IncompatibleTypes/Attributes: another n or sample version)"
                    ) from e
                time.sleep(0.02)
        # The largest buffer the service allows: the client drains it between polls and
        # never loses samples unless it stalls longer than that many periods.
        buf = service.static_config.subscriber_max_buffer_size
        return service.subscriber_builder().buffer_size(buf).create()

    def _drain(self, sub, t):
        while True:
            sample = sub.receive()
            if sample is None:
                return
            value = copy_payload(sample, t)
            sample.delete()  # at most MAX_BORROWED_SAMPLES may be held
            yield value

    def poll(self) -> Iterator[Tuple[str, ctypes.Structure]]:
        """Every sample queued now, as ("state" | "command" | "status", copy)."""
        for s in self._drain(self.state, self.State):
            yield "state", s
        for c in self._drain(self.command, self.Command):
            yield "command", c
        if self.status is not None:
            for st in self._drain(self.status, LoopStatus):
                yield "status", st

    def samples(
        self,
        timeout: Optional[float] = None,
        interval: float = 0.002,
        idle: Optional[float] = None,
    ) -> Iterator[Tuple[str, ctypes.Structure]]:
        """Poll every ``interval`` s until ``timeout`` s (None: forever), ``idle`` s without
        a sample after the first (None: no limit; a plant that died sends no END_OF_RUN) or the plant's last
        state (``END_OF_RUN``), then one more poll for the command answering it."""
        end = None if timeout is None else time.monotonic() + timeout
        last = False
        seen: Optional[float] = None  # the idle limit starts with the first sample
        while end is None or time.monotonic() < end:
            for kind, s in self.poll():
                seen = time.monotonic()
                if kind == "state" and s.flags & STATE_FLAG_END_OF_RUN:
                    last = True
                yield kind, s
            if idle is not None and seen is not None and time.monotonic() - seen > idle:
                return
            if last:
                time.sleep(0.05)
                yield from self.poll()
                return
            time.sleep(interval)

    def close(self):
        for attr in ("state", "command", "status"):
            port = getattr(self, attr, None)
            if port is not None:
                port.delete()
                setattr(self, attr, None)
        # The node goes with its last reference (the bindings have no explicit delete).
        self.node = None

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        self.close()


class Joiner:
    """Joins states and commands by seq (a command answers the state of the same seq) and
    gives the pairs in seq order: a state waits for its command until ``max_pending`` later
    states arrived (then it is given with None: the controller did not answer it, or the
    command was lost)."""

    def __init__(self, max_pending: int = 1000):
        self.states: Dict[int, ctypes.Structure] = {}
        self.commands: Dict[int, ctypes.Structure] = {}
        self.max_pending = max_pending
        self.newest = -1

    def add(self, kind: str, s) -> Iterator[Tuple[ctypes.Structure, Optional[ctypes.Structure]]]:
        """The pairs complete after this sample, in seq order."""
        seq = s.header.seq
        if kind == "state":
            self.states[seq] = s
            self.newest = max(self.newest, seq)
        elif kind == "command":
            self.commands[seq] = s
        yield from self._ready()

    def _ready(self):
        while self.states:
            oldest = min(self.states)
            if oldest in self.commands:
                yield self.states.pop(oldest), self.commands.pop(oldest)
            elif oldest + self.max_pending < self.newest:
                yield self.states.pop(oldest), None
            else:
                break
        # Commands whose state never came (it was published before we subscribed, or lost).
        for seq in [k for k in self.commands if k + self.max_pending < self.newest]:
            del self.commands[seq]

    def flush(self) -> Iterator[Tuple[ctypes.Structure, Optional[ctypes.Structure]]]:
        """Everything still pending, in seq order."""
        for seq in sorted(self.states):
            yield self.states[seq], self.commands.get(seq)
        self.states.clear()
        self.commands.clear()


# --- Peers: an external controller or plant (docs/interop.md "Writing a controller",
# "Writing a plant"). A peer publishes on one of the loop's streams, so it must follow the
# loop's rules: one publisher per stream, the header, seq and timing contract below.

#: docs/interop.md "Command flags": set by every command of a law outside fuzzyloop.
COMMAND_FLAG_EXTERNAL_LAW = COMMAND_FLAGS["EXTERNAL_LAW"]
COMMAND_FLAG_SAFE_ANSWER = COMMAND_FLAGS["SAFE_ANSWER"]
#: The peers' own subscriber buffer (crates/ipc ``qos::PEER_BUFFER``): only the newest sample
#: matters to a peer.
PEER_BUFFER = 8
EVENT_MAX_LISTENERS = 8
EVENT_MAX_NOTIFIERS = 1  # one notifier per event (docs/interop.md): the peer itself
EVENT_MAX_NODES = 16


def now_ns() -> int:
    """CLOCK_MONOTONIC [ns]: the clock of every timestamp on the wire."""
    return time.clock_gettime_ns(time.CLOCK_MONOTONIC)


def _finite(values) -> bool:
    return all(math.isfinite(v) for v in values)


def apply_realtime(priority: int = 79, cpu: Optional[int] = 1) -> list:
    """fuzzyloop's controller defaults (``rt.controller_priority`` SCHED_FIFO 79 on
    ``rt.controller_cpu`` 1) for this process, best effort: returns what could not be applied.
    The same conditions as the built-in controller (a Python law is still slower)."""
    warnings = []
    if cpu is not None:
        try:
            os.sched_setaffinity(0, {cpu})
        except OSError as e:
            warnings.append(f"cpu {cpu}: {e}")
    if priority > 0:
        try:
            os.sched_setscheduler(0, os.SCHED_FIFO, os.sched_param(priority))
        except OSError as e:
            warnings.append(f"SCHED_FIFO {priority}: {e} (needs root or RLIMIT_RTPRIO)")
    return warnings


class Peer:
    """The ports of an external controller (``role="controller"``) or plant (``"plant"``)
    on one instance. Opens the loop's services (never creates them: ``fuzzyloop run
    --controller external`` / ``--plant external`` has created them when it says it waits),
    and fails with a message naming both sides when the loop is of another n or sample
    version, or when the stream it must publish on already has its one publisher."""

    def __init__(
        self,
        role: str,
        instance: str = "fuzzyloop",
        dof: int = 1,
        domain: Optional[Domain] = None,
        open_timeout: float = 30.0,
        sample_version: int = SAMPLE_VERSION,
    ):
        if role not in ("controller", "plant"):
            raise ValueError(f"role {role!r}: 'controller' or 'plant'")
        iox2 = _iox2()
        iox2.set_log_level(iox2.LogLevel.Error)
        self.iox2 = iox2
        self.role = role
        self.instance = instance
        self.dof = dof
        self.sample_version = sample_version
        self.domain = domain or Domain.from_env()
        self.State = state_sample(dof)
        self.Command = command_sample(dof)
        self.cfg = self.domain.config()
        self.node = (
            iox2.NodeBuilder.new()
            .name(iox2.NodeName.new(f"fuzzyloop.{instance}.{role}-py-{os.getpid()}"))
            .config(self.cfg)
            .signal_handling_mode(iox2.SignalHandlingMode.Disabled)
            .create(iox2.ServiceType.Ipc)
        )
        deadline = time.monotonic() + open_timeout
        state = self._open("state", self.State, deadline)
        command = self._open("command", self.Command, deadline)
        # The stream the other side publishes on: its publisher count says it is there.
        self.peer_stream = state if role == "controller" else command
        if role == "controller":
            self.sub = state.subscriber_builder().buffer_size(PEER_BUFFER).create()
            self.pub = self._publisher(command, "command")
            self.listener = self._event("state-event").listener_builder().create()
            self.notifier = self._event("command-event").notifier_builder().create()
        else:
            self.sub = command.subscriber_builder().buffer_size(PEER_BUFFER).create()
            self.pub = self._publisher(state, "state")
            self.listener = self._event("command-event").listener_builder().create()
            self.notifier = self._event("state-event").notifier_builder().create()

    def _declared(self, what: str) -> str:
        """What the existing service says it is (its fuzzyloop.dof / fuzzyloop.version)."""
        iox2 = self.iox2
        want = f"fuzzyloop/{self.instance}/{what}"
        try:
            get = lambda x: x() if callable(x) else x  # noqa: E731 (methods in 0.10)
            for d in iox2.Service.list(self.cfg, iox2.ServiceType.Ipc):
                if get(get(d.name).to_string) != want:
                    continue
                kv = {}
                for a in get(get(d.attributes).values):
                    kv[get(get(a.key).to_string)] = get(get(a.value).to_string)
                return (
                    f"n = {kv.get('fuzzyloop.dof', '?')}, "
                    f"sample version {kv.get('fuzzyloop.version', '?')}"
                )
        except Exception as e:  # the listing is for the message only
            return f"another n or sample version ({e!r})"
        return "another n or sample version"

    def _open(self, what: str, t, deadline: float):
        iox2 = self.iox2
        name = iox2.ServiceName.new(f"fuzzyloop/{self.instance}/{what}")
        verifier = (
            iox2.AttributeVerifier.new()
            .require(
                iox2.AttributeKey.new("fuzzyloop.dof"), iox2.AttributeValue.new(str(self.dof))
            )
            .require(
                iox2.AttributeKey.new("fuzzyloop.version"),
                iox2.AttributeValue.new(str(self.sample_version)),
            )
        )
        while True:
            try:
                return (
                    self.node.service_builder(name)
                    .publish_subscribe(t)
                    .enable_safe_overflow(True)
                    .history_size(HISTORY_SIZE)
                    .subscriber_max_borrowed_samples(MAX_BORROWED_SAMPLES)
                    .subscriber_max_buffer_size(PEER_BUFFER)
                    .max_publishers(MAX_PUBLISHERS)
                    .max_subscribers(MAX_SUBSCRIBERS)
                    .max_nodes(MAX_NODES)
                    .open_with_attributes(verifier)
                )
            except iox2.PublishSubscribeOpenError as e:
                if "Incompatible" in repr(e):
                    raise SystemExit(
                        f"error: fuzzyloop/{self.instance}/{what} belongs to a loop of "
                        f"{self._declared(what)}; this {self.role} is built for n = {self.dof}, "
                        f"sample version {self.sample_version}: give both the same n and "
                        f"version ({e!r})"
                    ) from e
                if "DoesNotExist" not in repr(e) or time.monotonic() > deadline:
                    raise SystemExit(
                        f"error: cannot open fuzzyloop/{self.instance}/{what} in {self.domain}: "
                        f"{e!r}; start `fuzzyloop run --{self.role} external --instance "
                        f"{self.instance}` first (it creates the services and waits for you)"
                    ) from e
                time.sleep(0.02)

    def _publisher(self, service, what: str):
        try:
            return service.publisher_builder().create()
        except self.iox2.PublisherCreateError as e:
            raise SystemExit(
                f"error: fuzzyloop/{self.instance}/{what} already has its publisher (a "
                f"fuzzyloop stream has exactly one): another {self.role} runs on instance "
                f"{self.instance!r}; stop it first ({e!r})"
            ) from e

    def _event(self, what: str):
        iox2 = self.iox2
        return (
            self.node.service_builder(iox2.ServiceName.new(f"fuzzyloop/{self.instance}/{what}"))
            .event()
            .max_listeners(EVENT_MAX_LISTENERS)
            .max_notifiers(EVENT_MAX_NOTIFIERS)
            .max_nodes(EVENT_MAX_NODES)
            .open_or_create()
        )

    def peer_publishers(self) -> int:
        """Publishers on the other side's stream (1 once the loop's process is there)."""
        return self.peer_stream.dynamic_config.number_of_publishers

    def wait(self, timeout_s: float):
        """Sleep until the peer's event (a state for a controller, a command for a plant) or
        ``timeout_s``."""
        # At least 1 µs: iceoryx2 waits with SO_RCVTIMEO in whole µs, and 0 µs means "no
        # timeout" to the kernel (the wait would block until the next event).
        self.listener.timed_wait(self.iox2.Duration.from_secs_f64(max(timeout_s, 1e-6)))

    def drain_events(self):
        self.listener.try_wait()

    def receive(self):
        """The queued samples, oldest first, as (copy, publisher id)."""
        t = self.State if self.role == "controller" else self.Command
        while True:
            s = self.sub.receive()
            if s is None:
                return
            origin = s.header.publisher_id.value
            value = copy_payload(s, t)
            s.delete()
            yield value, origin

    def publish(self, value):
        """Publish a sample and wake the other side."""
        self.pub.loan_uninit().write_payload(value).send()
        self.notifier.notify()

    def header_ok(self, h) -> bool:
        return h.version == self.sample_version and h.dof == self.dof

    def close(self):
        for attr in ("sub", "pub", "listener", "notifier"):
            port = getattr(self, attr, None)
            if port is not None:
                port.delete()
                setattr(self, attr, None)
        self.peer_stream = None
        self.node = None


@dataclass
class Reference:
    """The run's desired trajectory (paper.md §5): r(t) = amplitude·sin(2π·frequency·t) +
    offset filtered by a·b/((s+a)(s+b)), discretised exactly (zero-order hold on r), as
    fuzzyloop's controller computes it (crates/trajectory). One joint."""

    period: float = 1e-3
    amplitude: float = 1.0
    frequency: float = 0.2
    offset: float = 0.0
    phase: float = 0.0
    a: float = 5.0
    b: float = 20.0
    q0: float = 0.0

    @staticmethod
    def from_config(path: Optional[str]) -> "Reference":
        """The defaults, or ``timing.period`` and a sine ``[trajectory]`` of a config file."""
        ref = Reference()
        if not path:
            return ref
        import tomllib

        with open(path, "rb") as f:
            cfg = tomllib.load(f)
        first = lambda v, d: (v[0] if isinstance(v, list) else v) if v is not None else d
        ref.period = cfg.get("timing", {}).get("period", ref.period)
        t = cfg.get("trajectory", {})
        if t.get("reference", "sine") != "sine":
            raise SystemExit(f"error: {path}: this example follows a sine reference only")
        ref.amplitude = first(t.get("amplitude"), ref.amplitude)
        ref.frequency = first(t.get("frequency"), ref.frequency)
        ref.offset = first(t.get("offset"), ref.offset)
        ref.phase = first(t.get("phase"), ref.phase)
        ref.a = t.get("a", ref.a)
        ref.b = t.get("b", ref.b)
        ref.q0 = first(cfg.get("plant", {}).get("initial_position"), ref.q0)
        return ref

    def __post_init__(self):
        a, b, ts = self.a, self.b, self.period
        # exp(A·Ts) of A = [[0, 1], [−ab, −(a+b)]] (eigenvalues −a, −b; a ≠ b).
        ea, eb = math.exp(-a * ts), math.exp(-b * ts)
        d = b - a
        self.ad = [
            [(b * ea - a * eb) / d, (ea - eb) / d],
            [-a * b * (ea - eb) / d, (b * eb - a * ea) / d],
        ]
        self.bd = [1.0 - self.ad[0][0], -self.ad[1][0]]
        self.x, self.v, self.next_k = self.q0, 0.0, 0

    def r(self, k: int) -> float:
        t = k * self.period
        return (
            self.amplitude * math.sin(2.0 * math.pi * self.frequency * t + self.phase)
            + self.offset
        )

    def _advance(self, r: float):
        x, v, ad, bd = self.x, self.v, self.ad, self.bd
        self.x = ad[0][0] * x + ad[0][1] * v + bd[0] * r
        self.v = ad[1][0] * x + ad[1][1] * v + bd[1] * r

    def at(self, k: int) -> Tuple[float, float, float]:
        """(q_d, q̇_d, q̈_d) at period k (k ≥ the last one asked; the filter advances to it)."""
        if k < self.next_k:
            self.x, self.v, self.next_k = self.q0, 0.0, 0
        while self.next_k < k:
            self._advance(self.r(self.next_k))
            self.next_k += 1
        r = self.r(k)
        qd, vd = self.x, self.v
        acc = self.a * self.b * (r - qd) - (self.a + self.b) * vd
        self._advance(r)
        self.next_k = k + 1
        return qd, vd, acc


class ControllerLoop:
    """Run a law as the controller of an instance: ``law(k, q, qdot, flags) -> (u, q_d,
    qdot_d)`` (lists of n floats) is called once per state; this class does the waits, the
    header check, the binding to the first plant (samples of another publisher are refused
    while it is alive), the safe answer u = 0 to a non-finite state, the command's header,
    times, ``publish_index`` and ``EXTERNAL_LAW`` flag, and returns after the plant's
    END_OF_RUN state."""

    def __init__(self, peer: Peer, plant_timeout: float = 30.0, rebind_after: float = 0.01):
        self.peer = peer
        self.plant_timeout = plant_timeout
        self.rebind_after = rebind_after
        self.counts = {"commands": 0, "refused_header": 0, "refused_foreign": 0,
                       "refused_stale": 0, "safe_answers": 0, "skipped": 0}

    def run(self, law) -> dict:
        peer, n, c = self.peer, self.peer.dof, self.counts
        bound, bound_at, next_k = None, 0.0, 0
        started, last = time.monotonic(), None
        index = 0
        while True:
            peer.wait(0.05)
            newest = None
            for s, origin in peer.receive():
                t_recv = now_ns()
                if not peer.header_ok(s.header):
                    c["refused_header"] += 1
                    continue
                if bound is not None and origin != bound:
                    if time.monotonic() - bound_at < self.rebind_after:
                        c["refused_foreign"] += 1
                        continue
                elif bound is not None and 0 < s.header.seq < next_k:
                    c["refused_stale"] += 1
                    continue
                bound, bound_at, next_k = origin, time.monotonic(), s.header.seq + 1
                if newest is not None:
                    c["skipped"] += 1
                newest = (s, t_recv)
            if newest is None:
                ref = last if last is not None else started
                if time.monotonic() - ref > self.plant_timeout:
                    what = "went silent" if last is not None else "published no state"
                    raise SystemExit(
                        f"error: the plant of instance {peer.instance!r} {what} for "
                        f"{self.plant_timeout:.0f} s; start it (`fuzzyloop run --controller "
                        f"external --instance {peer.instance}`)"
                    )
                continue
            s, t_recv = newest
            last = time.monotonic()
            cmd = peer.Command()
            cmd.header.version, cmd.header.dof, cmd.header.seq = peer.sample_version, n, s.header.seq
            cmd.t_state_publish_ns = s.header.t_publish_ns
            cmd.t_receive_ns = t_recv
            cmd.publish_index = index
            cmd.flags = COMMAND_FLAG_EXTERNAL_LAW
            q, qdot = list(s.position), list(s.velocity)
            out = None
            if _finite(q) and _finite(qdot):
                out = law(s.header.seq, q, qdot, s.flags)
                if out is not None and not all(_finite(v) for v in out):
                    out = None
            if out is None:
                cmd.flags |= COMMAND_FLAG_SAFE_ANSWER  # u = 0 (the zeroed command)
                c["safe_answers"] += 1
            else:
                u, qd, vd = out
                for j in range(n):
                    cmd.command[j], cmd.desired_position[j], cmd.desired_velocity[j] = u[j], qd[j], vd[j]
            t_pub = now_ns()
            cmd.compute_ns = t_pub - t_recv
            cmd.header.t_publish_ns = t_pub
            peer.publish(cmd)
            index += 1
            c["commands"] += 1
            if s.flags & STATE_FLAG_END_OF_RUN:
                return c
