#!/usr/bin/env python3
"""An external controller in Python: a PD law with inertia feed-forward closes the loop on
fuzzyloop's motor (docs/interop.md "Writing a controller").

    fuzzyloop run --controller external --instance demo &
    python3 clients/python/examples/pd_controller.py --instance demo

u = J·q̈_d − Kd·(q̇ − q̇_d) − Kp·(q − q_d), clamped to ±u_max. Kp = K·Λ = 2 N·m/rad and
Kd = J·Λ + K = 0.146 N·m·s/rad make it the paper's baseline (5.5) written as a PD, so it reaches
the baseline's RMS error ≈ 0.13 rad (paper.md §6). Exits 0 after the plant's END_OF_RUN state.
Needs ``python3 -m pip install iceoryx2==0.10.0``.
"""

import argparse
import os
import sys

try:
    import fuzzyloop_client as fl
except ImportError:  # run from the repository without `pip install ./clients/python`
    sys.path.insert(0, os.path.join(os.path.dirname(os.path.abspath(__file__)), ".."))
    import fuzzyloop_client as fl  # noqa: E402


def main() -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--instance", default="fuzzyloop")
    p.add_argument("--config", help="the run's config (period, trajectory); defaults if absent")
    p.add_argument("--kp", type=float, default=2.0)
    p.add_argument("--kd", type=float, default=0.146)
    p.add_argument("--inertia", type=float, default=0.0023, help="J for the feed-forward")
    p.add_argument("--u-max", type=float, default=5.0)
    p.add_argument("--timeout", type=float, default=30.0, help="s to wait for the plant")
    p.add_argument("--dof", type=int, default=1, help="n this controller is built for")
    p.add_argument("--sample-version", type=int, default=fl.SAMPLE_VERSION,
                   help="sample version to claim (another one shows the refusal)")
    p.add_argument("--no-rt", action="store_true",
                   help="do not apply fuzzyloop's controller defaults (SCHED_FIFO 79, CPU 1)")
    a = p.parse_args()
    ref = fl.Reference.from_config(a.config)
    if not a.no_rt:
        for w in fl.apply_realtime():
            print(f"pd_controller.py: real-time setting not applied: {w}", file=sys.stderr)
    # (before joining: the plant starts its clock when our command publisher appears)
    peer = fl.Peer("controller", a.instance, dof=a.dof, open_timeout=a.timeout,
                   sample_version=a.sample_version)

    def pd(k, q, qdot, flags):
        qd, vd, acc = ref.at(k)
        u = a.inertia * acc - a.kd * (qdot[0] - vd) - a.kp * (q[0] - qd)
        return [max(-a.u_max, min(a.u_max, u))], [qd], [vd]

    counts = fl.ControllerLoop(peer, plant_timeout=a.timeout).run(pd)
    print("pd_controller.py: " + ", ".join(f"{v} {k}" for k, v in counts.items()),
          file=sys.stderr)
    peer.close()
    return 0


if __name__ == "__main__":
    sys.exit(main())
