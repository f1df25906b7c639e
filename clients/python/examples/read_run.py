#!/usr/bin/env python3
"""Read a finished run's log and print its tracking error as fuzzyloop's report does.

    python3 clients/python/examples/read_run.py runs/latest [--numpy]

The RMS of q − q_d over the periods with t ≥ 2 s that have a command (report.json
``tracking.rms_error_after_2s``), from ``fuzzyloop_client.read_run``: a pandas DataFrame when
pandas is installed, else numpy arrays (``--numpy`` asks for them); the units come with it.
"""

import argparse
import json
import os
import sys

try:
    import fuzzyloop_client as fl
except ImportError:  # run from the repository without `pip install ./clients/python`
    sys.path.insert(0, os.path.join(os.path.dirname(os.path.abspath(__file__)), ".."))
    import fuzzyloop_client as fl  # noqa: E402

import numpy as np  # noqa: E402


def main():
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("run_dir")
    ap.add_argument("--numpy", action="store_true", help="numpy arrays even with pandas installed")
    args = ap.parse_args()
    log = fl.read_run(args.run_dir, pandas=False if args.numpy else None)
    units = log.units if isinstance(log, fl.RunLog) else log.attrs["units"]
    names = list(log.keys()) if isinstance(log, fl.RunLog) else list(log.columns)
    joints = [n[2:] for n in names if n == "q" or (n.startswith("q_") and n[2:].isdigit())]
    sq, count = 0.0, 0
    t = np.asarray(log["t"])
    for j in joints:
        q = np.asarray(log["q" + (f"_{j}" if j else "")], dtype=float)
        qd = np.asarray(log["q_d" + (f"_{j}" if j else "")], dtype=float)
        sel = (t >= 2.0 - 1e-9) & ~np.isnan(qd)  # no q_d: no command that period
        e = q[sel] - qd[sel]
        sq += float(np.dot(e, e))
        count += int(sel.sum())
    rms = (sq / count) ** 0.5 if count else None
    print(json.dumps({
        "rows": len(t),
        "kind": "RunLog" if isinstance(log, fl.RunLog) else type(log).__name__,
        "rms_error_after_2s": rms,
        "unit": units["q" if "q" in units else "q_1"],
    }))


if __name__ == "__main__":
    main()
