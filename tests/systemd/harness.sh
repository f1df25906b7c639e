#!/usr/bin/env bash
# Boot a real systemd as PID 1 of new pid/mount/uts/ipc/cgroup namespaces, on an overlay of
# the host root so nothing it writes touches the host (shared/spec/systemd-testing.md).
#
#   harness.sh start NAME XDIR   boot; XDIR (host) is bound at /srv/fuzzyloop-test in the guest;
#                                prints the host PID of the guest's systemd when it is running
#   harness.sh exec NAME CMD...  run CMD inside the guest (all namespaces), with a timeout
#   harness.sh stop NAME         poweroff, wait, kill leftovers, remove the cgroup
set -euo pipefail
cmd=$1; name=$2
state=/run/fuzzyloop-harness-$name
cg=/sys/fs/cgroup/unified/fuzzyloop-$name

guest_pid() { cat "$state/pid" 2>/dev/null; }

case "$cmd" in
start)
  xdir=$3
  mkdir -p "$state" "$cg"
  cat > "$state/inner.sh" <<'INNER'
#!/usr/bin/env bash
# PID 1 of the new namespaces until it execs systemd.
set -eu
xdir=$1; name=$2
r=/run/fl-guest-$name
mkdir -p "$r"
mount -t tmpfs tmpfs "$r"
mkdir -p "$r/upper" "$r/work" "$r/root"
mount -t overlay overlay -o "lowerdir=/,upperdir=$r/upper,workdir=$r/work" "$r/root"
R=$r/root
mount -t proc proc "$R/proc"
mount --bind "$R/proc/sys" "$R/proc/sys"; mount -o remount,bind,ro "$R/proc/sys"
mount -t sysfs -o ro sysfs "$R/sys"
mount -t cgroup2 cgroup2 "$R/sys/fs/cgroup"
mount -t tmpfs -o mode=755 tmpfs "$R/dev"
for d in null zero full random urandom tty; do touch "$R/dev/$d"; mount --bind "/dev/$d" "$R/dev/$d"; done
# PM QoS (rt.cpu_dma_latency_us): the host's file, so that a hold in the guest is a real one.
if [ -e /dev/cpu_dma_latency ]; then touch "$R/dev/cpu_dma_latency"; mount --bind /dev/cpu_dma_latency "$R/dev/cpu_dma_latency"; fi
mkdir -p "$R/dev/pts" "$R/dev/shm"
mount -t devpts -o newinstance,ptmxmode=0666 devpts "$R/dev/pts"; ln -sf pts/ptmx "$R/dev/ptmx"
mount -t tmpfs -o mode=1777 tmpfs "$R/dev/shm"
mount -t tmpfs -o mode=755 tmpfs "$R/run"
mount -t tmpfs -o mode=1777 tmpfs "$R/tmp"
mkdir -p "$R/srv/fuzzyloop-test"; mount --bind "$xdir" "$R/srv/fuzzyloop-test"
mkdir -p "$R/etc/tmpfiles.d"; ln -sf /dev/null "$R/etc/tmpfiles.d/tmp.conf"
# Nothing of the host's own units: only what the test installs, on a minimal boot.
echo "fuzzyloop-guest" > "$R/etc/hostname"
mkdir -p "$R/old"
cd "$R"; pivot_root . old
umount -l /old || true
exec env -i container=fuzzyloop PATH=/usr/sbin:/usr/bin:/sbin:/bin /lib/systemd/systemd --system --unit=basic.target
INNER
  chmod +x "$state/inner.sh"
  # The launcher moves itself into the child cgroup, then unshares; systemd becomes PID 1.
  setsid bash -c "echo \$\$ > '$cg/cgroup.procs'; exec unshare --pid --fork --mount --uts --ipc --cgroup --propagation private '$state/inner.sh' '$xdir' '$name'" \
    > "$xdir/boot.log" 2>&1 < /dev/null &
  echo $! > "$state/launcher"
  # Find the forked child of unshare (the guest's PID 1) and wait until it is running.
  for _ in $(seq 1 300); do
    child=$(pgrep -P "$(cat "$state/launcher")" 2>/dev/null | head -1 || true)
    if [ -n "$child" ] && [ "$(cat /proc/$child/comm 2>/dev/null)" = "systemd" ]; then
      echo "$child" > "$state/pid"
      st=$(timeout 5 nsenter -t "$child" -a systemctl is-system-running 2>/dev/null || true)
      case "$st" in running|degraded) echo "$child"; exit 0 ;; esac
    fi
    sleep 0.05
  done
  echo "guest systemd did not come up; boot log:" >&2; tail -30 "$xdir/boot.log" >&2
  exit 1
  ;;
exec)
  shift 2
  pid=$(guest_pid)
  exec timeout 60 nsenter -t "$pid" -a "$@"
  ;;
stop)
  pid=$(guest_pid || true)
  launcher=$(cat "$state/launcher" 2>/dev/null || true)
  if [ -n "$pid" ] && kill -0 "$pid" 2>/dev/null; then
    kill -s RTMIN+4 "$pid" 2>/dev/null || true
    for _ in $(seq 1 200); do kill -0 "$pid" 2>/dev/null || break; sleep 0.05; done
  fi
  # Anything left in our cgroup (and below) is ours: kill it.
  for f in $(find "$cg" -name cgroup.procs 2>/dev/null); do
    for p in $(cat "$f" 2>/dev/null); do kill -9 "$p" 2>/dev/null || true; done
  done
  [ -n "$launcher" ] && kill -9 "$launcher" 2>/dev/null || true
  sleep 0.2
  find "$cg" -depth -type d -exec rmdir {} \; 2>/dev/null || true
  rm -rf "$state"
  ;;
*) echo "usage: $0 start|exec|stop NAME ..." >&2; exit 2 ;;
esac
