#!/usr/bin/env python3
"""Print q, q_d and u of a running loop live (about ten lines a second).

    python3 clients/python/examples/print_live.py --instance fuzzyloop
"""

import argparse
import os
import sys
import time

try:
    import fuzzyloop_client as fl
except ImportError:  # run from the repository without `pip install ./clients/python`
    sys.path.insert(0, os.path.join(os.path.dirname(os.path.abspath(__file__)), ".."))
    import fuzzyloop_client as fl  # noqa: E402


def main():
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--instance", default="fuzzyloop")
    ap.add_argument("--dof", type=int, default=1)
    ap.add_argument("--every", type=float, default=0.1, help="seconds between two lines")
    ap.add_argument("--duration", type=float, default=None)
    a = ap.parse_args()
    with fl.Client(a.instance, dof=a.dof) as client:
        joiner = fl.Joiner()
        last = 0.0
        print(f"{'k':>8} {'q [rad]':>14} {'q_d [rad]':>14} {'u [Nm]':>14}")
        try:
            for kind, s in client.samples(timeout=a.duration):
                for st, c in joiner.add(kind, s):
                    now = time.monotonic()
                    if c is None or now - last < a.every:
                        continue
                    last = now
                    for j in range(a.dof):
                        print(
                            f"{st.header.seq:>8} {st.position[j]:>14.6g} "
                            f"{c.desired_position[j]:>14.6g} {c.command[j]:>14.6g}"
                            + (f"  joint {j + 1}" if a.dof > 1 else ""),
                            flush=True,
                        )
        except KeyboardInterrupt:
            pass


if __name__ == "__main__":
    main()
