#!/usr/bin/env python3
"""Record a running loop's states and commands to CSV, one row per period k (state and the
command answering it, joined by seq; empty command fields when none arrived).

    python3 clients/python/examples/record_csv.py --instance fuzzyloop --out rec.csv

Stops at the plant's last period (END_OF_RUN), after --duration, after --idle-timeout
without samples, or on Ctrl-C.
Floats are written with repr(), the shortest text that reads back as the same double.
"""

import argparse
import csv
import os
import sys

try:
    import fuzzyloop_client as fl
except ImportError:  # run from the repository without `pip install ./clients/python`
    sys.path.insert(0, os.path.join(os.path.dirname(os.path.abspath(__file__)), ".."))
    import fuzzyloop_client as fl  # noqa: E402

STATE_SCALARS = ["t_tick_ns", "t_wake_ns", "flags", "misses_total", "compute_ns"]
STATE_ARRAYS = [
    ("q", "position"),
    ("qdot", "velocity"),
    ("friction", "friction"),
    ("applied_u", "applied_command"),
    ("true_q", "true_position"),
    ("true_qdot", "true_velocity"),
]
COMMAND_SCALARS = [
    ("t_ctrl_recv_ns", "t_receive_ns"),
    ("ctrl_compute_ns", "compute_ns"),
    ("publish_index", "publish_index"),
    ("rho_hat", "weight_bound_estimate"),
    ("eps_hat", "approximation_bound_estimate"),
    ("effective_gain", "effective_gain"),
    ("gain_limit", "gain_limit"),
    ("command_flags", "flags"),
    ("skipped_states", "skipped_states"),
]
COMMAND_ARRAYS = [
    ("u", "command"),
    ("q_d", "desired_position"),
    ("qdot_d", "desired_velocity"),
    ("s", "filtered_error"),
    ("compensation", "compensation"),
    ("u_w", "robust_weight_term"),
    ("u_eps", "robust_approximation_term"),
]


def cols(name, n):
    return [name] if n == 1 else [f"{name}_{j + 1}" for j in range(n)]


def header(n):
    h = ["k", "t_state_pub_ns"] + STATE_SCALARS
    for c, _ in STATE_ARRAYS:
        h += cols(c, n)
    h += ["t_cmd_pub_ns"] + [c for c, _ in COMMAND_SCALARS]
    for c, _ in COMMAND_ARRAYS:
        h += cols(c, n)
    return h


def fmt(v):
    return repr(float(v)) if isinstance(v, float) else str(v)


def row(n, s, c):
    r = [s.header.seq, s.header.t_publish_ns] + [getattr(s, f) for f in STATE_SCALARS]
    for _, f in STATE_ARRAYS:
        r += list(getattr(s, f))
    if c is None:
        r += [""] * (1 + len(COMMAND_SCALARS) + n * len(COMMAND_ARRAYS))
    else:
        r += [c.header.t_publish_ns] + [getattr(c, f) for _, f in COMMAND_SCALARS]
        for _, f in COMMAND_ARRAYS:
            r += list(getattr(c, f))
    return [fmt(v) for v in r]


def main():
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--instance", default="fuzzyloop")
    ap.add_argument("--dof", type=int, default=1, help="n of the loop (1 motor, 2 arm, 6 chain)")
    ap.add_argument("--out", required=True, help="CSV file to write (refused if it exists)")
    ap.add_argument("--duration", type=float, default=None, help="seconds (default: until the run ends)")
    ap.add_argument("--open-timeout", type=float, default=10.0, help="seconds to wait for the loop's services")
    ap.add_argument("--idle-timeout", type=float, default=5.0, help="stop after this many seconds without a sample once one came (a plant that died)")
    ap.add_argument("--ready", help="file created once subscribed (for scripts)")
    a = ap.parse_args()
    if os.path.exists(a.out):
        sys.exit(f"record_csv: {a.out} exists; pick another --out")
    states = commands = 0
    with fl.Client(a.instance, dof=a.dof, open_timeout=a.open_timeout) as client, open(
        a.out, "x", newline=""
    ) as f:
        if a.ready:
            open(a.ready, "w").close()
        w = csv.writer(f)
        w.writerow(header(a.dof))
        joiner = fl.Joiner()
        try:
            for kind, s in client.samples(timeout=a.duration, idle=a.idle_timeout):
                states += kind == "state"
                commands += kind == "command"
                for st, c in joiner.add(kind, s):
                    w.writerow(row(a.dof, st, c))
        except KeyboardInterrupt:
            pass
        for st, c in joiner.flush():
            w.writerow(row(a.dof, st, c))
    print(f"record_csv: {states} states, {commands} commands -> {a.out}")


if __name__ == "__main__":
    main()
