"""The logger's CPU and disk cost of logging.format = "csv" against "both" (CSV + MCAP)
(issue 26 item 7). Runs `fuzzyloop run` for each plant and format, interleaved, and samples the
logger process's utime + stime from /proc/<pid>/stat (the logger is the run's child named
fuzzyloop-logger) until it exits; disk is the run directory's log*.csv and log*.mcap bytes.

Usage: python3 measure.py FUZZYLOOP_EXE OUT_DIR [DURATION_S] [ROUNDS]
Writes OUT_DIR/data.json (one record per run) and prints a Markdown table.
"""
import json
import os
import platform
import subprocess
import sys
import tempfile
import time

TICK = os.sysconf("SC_CLK_TCK")


def children(pid):
    out = []
    try:
        for t in os.listdir(f"/proc/{pid}/task"):
            with open(f"/proc/{pid}/task/{t}/children") as f:
                out += [int(c) for c in f.read().split()]
    except OSError:
        pass
    return out


def cmd0(pid):
    try:
        with open(f"/proc/{pid}/cmdline", "rb") as f:
            return f.read().split(b"\0")[0].decode()
    except OSError:
        return ""


def cpu_s(pid):
    with open(f"/proc/{pid}/stat") as f:
        rest = f.read().rsplit(")", 1)[1].split()
    # Fields 14 and 15 of stat(5) (utime, stime); rest[0] is field 3.
    return (int(rest[11]) + int(rest[12])) / TICK


def one(exe, plant, fmt, duration, scratch):
    cfg = os.path.join(scratch, f"{plant}-{fmt}.toml")
    base = "" if plant == "motor" else open(os.path.join(os.path.dirname(__file__), "../../../configs/arm.toml")).read()
    with open(cfg, "w") as f:
        f.write(base.replace("[logging]", "[logging_unused]") + f'\n[logging]\nformat = "{fmt}"\n')
    out = tempfile.mkdtemp(dir=scratch)
    run = subprocess.Popen(
        [exe, "run", "--config", cfg, "--duration", f"{duration}s", "--out", out,
         "--instance", f"logcost{os.getpid()}", "--json"],
        stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    logger, cpu, first, last = None, 0.0, None, None
    while run.poll() is None:
        if logger is None:
            logger = next((c for c in children(run.pid) if cmd0(c).endswith("fuzzyloop-logger")), None)
        if logger is not None:
            try:
                cpu = cpu_s(logger)
                now = time.monotonic()
                first = first or now
                last = now
            except OSError:
                pass
        time.sleep(0.1)
    assert run.returncode == 0, f"run failed: {run.returncode}"
    rd = next(os.path.join(out, d) for d in os.listdir(out) if d != "latest")
    csv = sum(os.path.getsize(os.path.join(rd, f)) for f in os.listdir(rd) if f.startswith("log") and f.endswith(".csv"))
    mcap = sum(os.path.getsize(os.path.join(rd, f)) for f in os.listdir(rd) if f.startswith("log") and f.endswith(".mcap"))
    rows = json.load(open(os.path.join(rd, "logger.json")))["rows"]
    return {"plant": plant, "format": fmt, "duration_s": duration, "rows": rows,
            "logger_cpu_s": cpu, "logger_seen_s": (last - first) if first else None,
            "csv_bytes": csv, "mcap_bytes": mcap, "load_before": os.getloadavg()}


def main():
    exe, out = sys.argv[1], sys.argv[2]
    duration = float(sys.argv[3]) if len(sys.argv) > 3 else 30
    rounds = int(sys.argv[4]) if len(sys.argv) > 4 else 2
    os.makedirs(out, exist_ok=True)
    scratch = tempfile.mkdtemp(prefix="logcost-")
    runs = []
    for r in range(rounds):
        for plant in ["motor", "arm"]:
            for fmt in ["csv", "both"]:
                rec = one(exe, plant, fmt, duration, scratch)
                rec["round"] = r
                runs.append(rec)
                print(json.dumps(rec), flush=True)
    data = {"machine": {"node": platform.node(), "uname": " ".join(platform.uname()),
                        "cpus": os.cpu_count()},
            "build": subprocess.run([exe, "--version"], capture_output=True, text=True).stdout.strip(),
            "runs": runs}
    with open(os.path.join(out, "data.json"), "w") as f:
        json.dump(data, f, indent=1)


main()
