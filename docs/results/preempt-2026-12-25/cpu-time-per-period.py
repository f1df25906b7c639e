#!/usr/bin/env python3
"""cpu-time-per-period.py DIR: join the run's log (missed periods) with the ftrace of DIR/trace.txt.
For every period [t_k, t_k+1) and each CPU: time in softirqs by vector, in hard irqs, and
per task (plant, controller, others, idle). Prints the totals, the means over missed periods
and over all periods, and the worst missed periods."""
import csv, glob, os, re, sys, collections

D = sys.argv[1]
run = [p for p in glob.glob(f"{D}/out/*") if os.path.isdir(p) and not os.path.islink(p)][0]
rows = list(csv.DictReader(open(f"{run}/log.csv")))
tick = [int(r["t_tick_ns"]) for r in rows]
flags = [int(r["plant_flags"]) for r in rows]
# x_{k+1} carries COMMAND_MISSED when period k had no valid command by t_{k+1}.
missed = [k for k in range(len(rows) - 1) if flags[k + 1] & 1]
period = tick[1] - tick[0]
t0, t1 = tick[0], tick[-1] + period

# Entry/exit events of a span: (kind, the name's field, starts it).
SPANS = {
    "softirq_entry": ("softirq", r"action=(\w+)", True),
    "softirq_exit": ("softirq", None, False),
    "irq_handler_entry": ("irq", r"name=(\S+)", True),
    "irq_handler_exit": ("irq", None, False),
}
line_re = re.compile(r"^\s*(.+?)-(\d+)\s+\[(\d+)\]\s+\S+\s+([\d.]+):\s+(\w+):\s*(.*)$")
# Per CPU: a list of (start, end, kind, name) intervals.
iv = collections.defaultdict(list)
cur = {}          # cpu -> (task, since)
soft = {}         # cpu -> (vec, since)
hard = {}
raises = collections.Counter()
for ln in open(f"{D}/trace.txt"):
    m = line_re.match(ln)
    if not m:
        continue
    comm, pid, cpu, ts, ev, rest = m.groups()
    cpu = int(cpu); t = int(round(float(ts) * 1e9))
    if ev == "sched_switch":
        a = dict(x.split("=", 1) for x in re.findall(r"(\w+=\S+)", rest))
        if cpu in cur:
            task, since = cur[cpu]
            iv[cpu].append((since, t, "task", task))
        nxt = a.get("next_comm", "?")
        cur[cpu] = (nxt, t)
    elif ev in SPANS:
        kind, field, start = SPANS[ev]
        open_ = soft if kind == "softirq" else hard
        if start:
            open_[cpu] = (re.search(field, rest).group(1), t)
        elif cpu in open_:
            name, since = open_.pop(cpu)
            iv[cpu].append((since, t, kind, name))
    elif ev == "softirq_raise":
        if t0 <= t < t1:
            raises[(cpu, re.search(r"action=(\w+)", rest).group(1))] += 1

def bucket_of(t):
    return (t - t0) // period

# Accumulate per period per cpu: kind/name -> ns.
per = collections.defaultdict(lambda: collections.defaultdict(collections.Counter))
def add(cpu, a, b, key):
    a = max(a, t0); b = min(b, t1)
    while a < b:
        k = bucket_of(a)
        end = min(b, t0 + (k + 1) * period)
        per[k][cpu][key] += end - a
        a = end

def task_key(task):
    if task.startswith("fuzzyloop-plan"): return "task:plant"
    if task.startswith("fuzzyloop-cont"): return "task:controller"
    if task.startswith("swapper"): return "task:idle"
    if task.startswith("fuzzyloop-logg"): return "task:logger"
    if task.startswith("fuzzyloop") or task.startswith("live-") or task.startswith("tokio"): return "task:live"
    if task.startswith("ksoftirqd"): return "task:ksoftirqd"
    if task.startswith("python"): return "task:clients"
    return "task:other"

for cpu, lst in iv.items():
    for a, b, kind, name in lst:
        add(cpu, a, b, task_key(name) if kind == "task" else f"{kind}:{name}")

cpus = sorted(iv)
keys = sorted({key for k in per for c in per[k] for key in per[k][c]})
n = len(tick)
print(f"{D}: {n} periods, {len(missed)} missed")
for cpu in cpus:
    print(f"CPU {cpu}: mean us per period, all periods / missed periods")
    for key in keys:
        allv = sum(per[k][cpu][key] for k in range(n)) / n / 1000
        mv = (sum(per[k][cpu][key] for k in missed) / len(missed) / 1000) if missed else 0
        if allv > 0.5 or mv > 5:
            print(f"  {key:32s} {allv:8.1f} {mv:8.1f}")
print("softirq raises in the run, per CPU:", dict(sorted(raises.items())))
# Worst missed periods: what held CPU 0 and 1 besides the loop.
print("missed periods (k: per CPU the non-loop, non-idle time in us, top items):")
for k in missed[:25]:
    parts = []
    for cpu in cpus:
        c = per[k][cpu]
        top = sorted(((v, key) for key, v in c.items() if key not in ("task:idle",)), reverse=True)[:4]
        parts.append(f"cpu{cpu}: " + ", ".join(f"{key} {v/1000:.0f}" for v, key in top))
    print(f"  k={k} wake {(int(rows[k]['t_wake_ns'])-tick[k])/1000:.0f}us | " + " | ".join(parts))
