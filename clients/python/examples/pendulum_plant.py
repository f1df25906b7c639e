#!/usr/bin/env python3
"""An external plant in Python: a damped pendulum integrated at 1 kHz publishes its states and
takes fuzzyloop's commands, driven by fuzzyloop's robust law (docs/interop.md "Writing a
plant").

    fuzzyloop run --plant external --instance demo &
    python3 clients/python/examples/pendulum_plant.py --instance demo --duration 10

Model (not the paper's motor): J·q̈ + b·q̇ + m·g·l·sin q = u with J = 0.0023 kg·m² (the motor's
inertia, which fuzzyloop's controller knows), b = 0.01 N·m·s/rad and m·g·l = 0.05 N·m: gravity and
damping are what the robust law does not know. RK4, 10 substeps per period.

The plant is the clock master: it publishes x_k at t_k = t_0 + k·Ts, takes the command for
period k that arrived before t_{k+1} (header, seq, the bound publisher, finite u — anything
else is refused and flagged), holds the last valid u on a miss (COMMAND_MISSED) and applies
u = 0 after ``rt.watchdog_periods`` consecutive misses (SAFE_STATE), and marks its last state
END_OF_RUN. Exits 0 at the end.
"""

import argparse
import math
import os
import sys
import time

try:
    import fuzzyloop_client as fl
except ImportError:  # run from the repository without `pip install ./clients/python`
    sys.path.insert(0, os.path.join(os.path.dirname(os.path.abspath(__file__)), ".."))
    import fuzzyloop_client as fl  # noqa: E402

F = fl.STATE_FLAGS


def main() -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--instance", default="fuzzyloop")
    p.add_argument("--config", help="the run's config (timing.period, rt.watchdog_periods)")
    p.add_argument("--duration", type=float, default=10.0, help="run length [s]")
    p.add_argument("--inertia", type=float, default=0.0023)
    p.add_argument("--damping", type=float, default=0.01)
    p.add_argument("--gravity-torque", type=float, default=0.05, help="m·g·l [N·m]")
    p.add_argument("--timeout", type=float, default=30.0, help="s to wait for the controller")
    a = p.parse_args()
    period, watchdog = 1e-3, 10
    if a.config:
        import tomllib

        with open(a.config, "rb") as f:
            cfg = tomllib.load(f)
        period = cfg.get("timing", {}).get("period", period)
        watchdog = cfg.get("rt", {}).get("watchdog_periods", watchdog)
    ts_ns = round(period * 1e9)
    periods = round(a.duration / period)
    peer = fl.Peer("plant", a.instance, dof=1, open_timeout=a.timeout)

    # Wait for the controller: a publisher on the command stream.
    deadline = time.monotonic() + a.timeout
    while peer.peer_publishers() == 0:
        if time.monotonic() > deadline:
            raise SystemExit(
                f"error: no controller connected to instance {a.instance!r} within "
                f"{a.timeout:.0f} s; start `fuzzyloop run --plant external --instance "
                f"{a.instance}` first"
            )
        time.sleep(0.005)
    J, b, mgl = a.inertia, a.damping, a.gravity_torque

    def f(q, v, u):
        return v, (u - b * v - mgl * math.sin(q)) / J

    def rk4(q, v, u, h, steps=10):
        dt = h / steps
        for _ in range(steps):
            k1q, k1v = f(q, v, u)
            k2q, k2v = f(q + 0.5 * dt * k1q, v + 0.5 * dt * k1v, u)
            k3q, k3v = f(q + 0.5 * dt * k2q, v + 0.5 * dt * k2v, u)
            k4q, k4v = f(q + dt * k3q, v + dt * k3v, u)
            q += dt / 6 * (k1q + 2 * k2q + 2 * k3q + k4q)
            v += dt / 6 * (k1v + 2 * k2v + 2 * k3v + k4v)
        return q, v

    q, v = 0.0, 0.0
    u_held, misses_run, misses_total = 0.0, 0, 0
    bound = None
    safe = False
    counts = {"misses": 0, "refused": 0, "foreign": 0, "safe_entries": 0}
    t0 = fl.now_ns() + 2 * ts_ns
    flags = 0
    k = 0
    State = peer.State
    while k < periods:
        t_k = t0 + k * ts_ns
        while fl.now_ns() < t_k:
            left = (t_k - fl.now_ns()) / 1e9
            if left > 2e-4:
                time.sleep(left - 1.5e-4)
        t_wake = fl.now_ns()
        s = State()
        s.header.version, s.header.dof, s.header.seq = fl.SAMPLE_VERSION, 1, k
        s.t_tick_ns, s.t_wake_ns = t_k, t_wake
        s.position[0], s.velocity[0] = q, v
        s.friction[0] = b * v
        s.applied_command[0] = u_held if not safe else 0.0
        s.true_position[0], s.true_velocity[0] = q, v
        s.flags = flags | (F["END_OF_RUN"] if k == periods - 1 else 0)
        s.misses_total = misses_total
        s.compute_ns = 0
        s.header.t_publish_ns = fl.now_ns()
        peer.publish(s)
        if s.flags & F["END_OF_RUN"]:
            break
        # The command for period k: until t_{k+1}.
        deadline_ns = t_k + ts_ns
        got = None
        flags = 0
        while got is None:
            for c, origin in peer.receive():
                if not peer.header_ok(c.header) or c.header.seq != k:
                    if c.header.seq != k and peer.header_ok(c.header):
                        continue  # another period's: stale or duplicate, not acted on
                    flags |= F["COMMAND_REFUSED"]
                    counts["refused"] += 1
                    continue
                if bound is not None and origin != bound and not safe:
                    flags |= F["FOREIGN_COMMAND"] | F["COMMAND_REFUSED"]
                    counts["foreign"] += 1
                    continue
                if not math.isfinite(c.command[0]):
                    flags |= F["COMMAND_REFUSED"]
                    counts["refused"] += 1
                    continue
                bound, got = origin, c.command[0]
            if got is not None:
                break
            left = deadline_ns - fl.now_ns()
            if left <= 0:
                break
            peer.wait(left / 1e9)
        if got is None:
            misses_run += 1
            misses_total += 1
            counts["misses"] += 1
            flags |= F["COMMAND_MISSED"]
            if misses_run >= watchdog and not safe:
                safe = True
                counts["safe_entries"] += 1
        else:
            misses_run = 0
            safe = False
            u_held = got
        if safe:
            flags |= F["SAFE_STATE"]
        u = 0.0 if safe else u_held
        q, v = rk4(q, v, u, period)
        k += 1
    print("pendulum_plant.py: " + ", ".join(f"{v} {k}" for k, v in counts.items())
          + f", {k + 1} states", file=sys.stderr)
    peer.close()
    return 0


if __name__ == "__main__":
    sys.exit(main())
