#!/bin/bash
# run.sh NAME CONFIG [clients|none]: a 10 s loop beside `fuzzyloop live` and its two clients
# (as tests/live_drops.rs), ftrace of softirqs, irqs and context switches on both CPUs.
set -e
NAME=$1; CFG=$2; MODE=${3:-clients}
B=${FUZZYLOOP_BIN:-fuzzyloop}
D=/tmp/softirq/$NAME; rm -rf $D; mkdir -p $D
T=/sys/kernel/tracing; [ -e $T/trace ] || mount -t tracefs nodev $T
echo 0 > $T/tracing_on; echo > $T/trace; echo mono > $T/trace_clock; echo 32768 > $T/buffer_size_kb
echo 0 > $T/events/enable
for e in irq_vectors/local_timer_entry irq_vectors/reschedule_entry irq_vectors/call_function_single_entry irq/softirq_entry irq/softirq_exit irq/softirq_raise irq/irq_handler_entry irq/irq_handler_exit sched/sched_switch sched/sched_wakeup; do echo 1 > $T/events/$e/enable; done
INST=sirq$$
PORT=$(python3 -c 'import socket; s=socket.socket(); s.bind(("127.0.0.1",0)); print(s.getsockname()[1])')
if [ "$MODE" = clients ]; then
  $B live --instance $INST --duration 60s --port $PORT > $D/live.out 2> $D/live.err &
  LIVE=$!
  python3 "$(dirname "$0")/live-clients.py" $PORT 14 > $D/clients.out 2>&1 &
  CL=$!
  sleep 2
fi
cat /proc/softirqs > $D/softirqs.before; grep '^cpu' /proc/stat > $D/stat.before
if [ -n "$LOAD" ]; then stress-ng --cpu 2 --timeout 14s > /dev/null 2>&1 & fi
echo 1 > $T/tracing_on
$B run --quiet --no-plots --duration 10s --instance $INST --config $CFG --out $D/out > $D/run.out 2>&1 || echo "run failed: $?"
echo 0 > $T/tracing_on
cat /proc/softirqs > $D/softirqs.after; grep '^cpu' /proc/stat > $D/stat.after
cat $T/trace > $D/trace.txt
echo 0 > $T/events/enable
if [ "$MODE" = clients ]; then wait $CL || true; kill -TERM $LIVE; wait $LIVE || true; fi
grep -h '"misses"' $D/out/*/report.json | head -2
ls $D/out
