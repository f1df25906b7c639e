//! The systemd units: verified by systemd-analyze, and run under a real systemd booted as
//! PID 1 of private namespaces (tests/systemd/harness.sh).

mod common;

use common::*;
use std::path::{Path, PathBuf};
use std::process::Command;
use std::time::{Duration, Instant};

fn install_to(dir: &Path) -> PathBuf {
    let units = dir.join("units");
    let out = run(
        Command::new(bin("fuzzyloop"))
            .args(["install-units", "--no-user", "--prefix"])
            .arg(dir.join("prefix"))
            .arg("--unit-dir")
            .arg(&units)
            .arg("--config-dir")
            .arg(dir.join("etc")),
        Duration::from_secs(30),
    );
    assert!(out.status.success(), "{}", stderr(&out));
    // Documentation= names the guide install-units put under --prefix, which exists.
    let unit = std::fs::read_to_string(units.join("fuzzyloop-plant@.service")).unwrap();
    let doc = unit
        .lines()
        .find_map(|l| l.strip_prefix("Documentation=file://"))
        .expect("Documentation= line");
    assert_eq!(
        Path::new(doc),
        dir.join("prefix/share/doc/fuzzyloop/deploy.md")
    );
    assert!(
        std::fs::read_to_string(doc).unwrap().contains("systemd"),
        "{doc}"
    );
    // A folder systemd does not read: the next step says so instead of `systemctl start`.
    let said = String::from_utf8_lossy(&out.stdout);
    assert!(said.contains("systemd does not read"), "{said}");
    units
}

#[test]
fn units_pass_systemd_analyze_verify() {
    if !have("systemd-analyze") {
        skip("systemd-analyze not installed (apt-get install systemd)");
        return;
    }
    let dir = Scratch::new("verify");
    let units = install_to(dir.path());
    // Templates are verified through an instance name next to them.
    let mut args: Vec<PathBuf> = Vec::new();
    for t in [
        "fuzzyloop-plant@",
        "fuzzyloop-controller@",
        "fuzzyloop-logger@",
        "fuzzyloop-bridge@",
    ] {
        args.push(units.join(format!("{t}fuzzyloop.service")));
    }
    args.push(units.join("fuzzyloop-prepare.service"));
    args.push(units.join("fuzzyloop@fuzzyloop.target"));
    args.push(units.join("fuzzyloop.target"));
    let out = run(
        Command::new("systemd-analyze")
            .arg("verify")
            .args(&args)
            .env("SYSTEMD_UNIT_PATH", format!("{}:", units.display())),
        Duration::from_secs(30),
    );
    let e = stderr(&out);
    // The fuzzyloop user exists only after install-units on the target machine.
    let real: Vec<&str> = e
        .lines()
        .filter(|l| {
            !l.trim().is_empty()
                && !l.contains("User=")
                && !l.contains("Group=")
                && !l.contains("fuzzyloop: ")
        })
        .collect();
    assert!(
        out.status.success() || real.is_empty(),
        "systemd-analyze verify:\n{e}"
    );
    assert!(real.is_empty(), "systemd-analyze verify complained:\n{e}");
}

struct Guest {
    name: String,
    harness: PathBuf,
}

impl Guest {
    fn exec(&self, args: &[&str]) -> std::process::Output {
        run(
            Command::new(&self.harness)
                .args(["exec", &self.name])
                .args(args),
            Duration::from_secs(90),
        )
    }
    fn sh(&self, script: &str) -> String {
        let o = self.exec(&["sh", "-c", script]);
        String::from_utf8_lossy(&o.stdout).into_owned()
    }
}

impl Drop for Guest {
    fn drop(&mut self) {
        let _ = run(
            Command::new(&self.harness).args(["stop", &self.name]),
            Duration::from_secs(60),
        );
    }
}

fn wait_until(what: &str, timeout: Duration, mut f: impl FnMut() -> bool) -> Duration {
    let start = Instant::now();
    while !f() {
        assert!(
            start.elapsed() < timeout,
            "timed out after {timeout:?} waiting for {what}"
        );
        std::thread::sleep(Duration::from_millis(50));
    }
    start.elapsed()
}

fn status(g: &Guest) -> Option<serde_json::Value> {
    let o = g.exec(&["/usr/local/bin/fuzzyloop", "status", "--json"]);
    serde_json::from_slice(&o.stdout).ok()
}

fn log_rows(g: &Guest) -> Vec<u64> {
    g.sh("cat /var/lib/fuzzyloop/fuzzyloop/log.csv 2>/dev/null | tail -n +2 | cut -d, -f1")
        .lines()
        .filter_map(|l| l.trim().parse().ok())
        .collect()
}

#[test]
fn target_runs_supervises_and_stops_under_real_systemd() {
    if !is_root()
        || !Path::new("/lib/systemd/systemd").exists()
        || !have("unshare")
        || !have("nsenter")
    {
        skip(
            "needs root, /lib/systemd/systemd, unshare and nsenter to boot a systemd in namespaces",
        );
        return;
    }
    if !Path::new("/sys/fs/cgroup/unified").is_dir()
        && !Path::new("/sys/fs/cgroup/cgroup.controllers").exists()
    {
        skip("no cgroup v2 hierarchy to give the guest systemd");
        return;
    }
    let x = Scratch::new("systemd");
    std::fs::create_dir_all(x.path().join("bin")).unwrap();
    // The one executable is all there is to install.
    std::fs::copy(bin("fuzzyloop"), x.path().join("bin").join("fuzzyloop")).unwrap();
    let harness = PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("tests/systemd/harness.sh");
    let name = instance("sd");
    let t0 = Instant::now();
    let boot = run(
        Command::new(&harness).args(["start", &name]).arg(x.path()),
        Duration::from_secs(60),
    );
    let g = Guest {
        name: name.clone(),
        harness: harness.clone(),
    };
    assert!(
        boot.status.success(),
        "guest did not boot: {}\n{}",
        stderr(&boot),
        std::fs::read_to_string(x.path().join("boot.log")).unwrap_or_default()
    );
    let boot_time = t0.elapsed();

    let inst = g.exec(&["/srv/fuzzyloop-test/bin/fuzzyloop", "install-units"]);
    assert!(inst.status.success(), "install-units: {}", stderr(&inst));
    // One file, plus role-name symlinks to it for people who type the old names.
    let links = g.sh("cd /usr/local/bin && for f in fuzzyloop-plant fuzzyloop-controller fuzzyloop-logger; do echo $f $(readlink $f); done; fuzzyloop-plant --version");
    for l in [
        "fuzzyloop-plant fuzzyloop",
        "fuzzyloop-controller fuzzyloop",
        "fuzzyloop-logger fuzzyloop",
        &format!("fuzzyloop-plant {}", fuzzyloop_ipc::BUILD_ID),
    ] {
        assert!(links.contains(l), "install-units links: {links}");
    }
    // The services hold the PM QoS as the unprivileged service user (the prepare unit opens
    // the file to their group); the host's file is put back as it was afterwards.
    let qos_file = std::path::Path::new("/dev/cpu_dma_latency");
    let _qos_restore = qos_file.exists().then(|| QosRestore::new(qos_file));
    assert!(g
        .exec(&[
            "sed",
            "-i",
            "s/^cpu_dma_latency_us = .*/cpu_dma_latency_us = 0/",
            "/etc/fuzzyloop/fuzzyloop.toml"
        ])
        .status
        .success());
    assert!(g.exec(&["systemctl", "daemon-reload"]).status.success());
    let t1 = Instant::now();
    let start = g.exec(&["timeout", "40", "systemctl", "start", "fuzzyloop.target"]);
    let start_time = t1.elapsed();
    let units = [
        "fuzzyloop-logger@fuzzyloop.service",
        "fuzzyloop-controller@fuzzyloop.service",
        "fuzzyloop-plant@fuzzyloop.service",
    ];
    let journal = |g: &Guest| g.sh("journalctl --no-pager -n 80 -u 'fuzzyloop-*' 2>&1");
    assert!(
        start.status.success(),
        "start failed: {}\n{}",
        stderr(&start),
        journal(&g)
    );
    for u in units {
        let st = g.sh(&format!("systemctl is-active {u}"));
        assert_eq!(st.trim(), "active", "{u}: {st}\n{}", journal(&g));
    }
    // Each process reads as its role: argv[0] in systemctl status / ps -f, comm in top, the
    // journal tag; all three run the one installed executable.
    for (unit, name, comm) in [
        (
            "fuzzyloop-plant@fuzzyloop.service",
            "fuzzyloop-plant",
            "fuzzyloop-plant",
        ),
        (
            "fuzzyloop-controller@fuzzyloop.service",
            "fuzzyloop-controller",
            "fuzzyloop-contr",
        ),
        (
            "fuzzyloop-logger@fuzzyloop.service",
            "fuzzyloop-logger",
            "fuzzyloop-logge",
        ),
    ] {
        let st = g.sh(&format!(
            "SYSTEMD_COLORS=0 systemctl status --no-pager -n 0 {unit}"
        ));
        assert!(
            st.contains(&format!(" {name} --config /etc/fuzzyloop/fuzzyloop.toml")),
            "systemctl status {unit}:\n{st}"
        );
        let p = g.sh(&format!(
            "p=$(systemctl show -p MainPID --value {unit}); cat /proc/$p/comm; readlink /proc/$p/exe"
        ));
        assert_eq!(
            p.lines().collect::<Vec<_>>(),
            [comm, "/usr/local/bin/fuzzyloop"],
            "{unit}"
        );
        let tags = g.sh(&format!(
            "journalctl --no-pager -o export _SYSTEMD_UNIT={unit} | grep -a ^SYSLOG_IDENTIFIER= | sort -u"
        ));
        assert_eq!(
            tags.trim(),
            format!("SYSLOG_IDENTIFIER={name}"),
            "journal tag of {unit}"
        );
    }
    if qos_file.exists() {
        for unit in [
            "fuzzyloop-plant@fuzzyloop.service",
            "fuzzyloop-controller@fuzzyloop.service",
        ] {
            let fds = g.sh(&format!(
                "ls -l /proc/$(systemctl show -p MainPID --value {unit})/fd"
            ));
            assert!(
                fds.contains("/dev/cpu_dma_latency"),
                "{unit} holds no PM QoS request (rt.cpu_dma_latency_us = 0):\n{fds}\n{}",
                journal(&g)
            );
        }
    }
    // Real time came from the units (the process reports inherited FIFO).
    let sched =
        g.sh("chrt -p $(systemctl show -p MainPID --value fuzzyloop-plant@fuzzyloop.service)");
    assert!(
        sched.contains("SCHED_FIFO") && sched.contains("80"),
        "plant scheduling: {sched}"
    );

    // The log grows, with consecutive sequence numbers.
    wait_until("log rows", Duration::from_secs(10), || {
        log_rows(&g).len() > 500
    });
    let a = log_rows(&g);
    std::thread::sleep(Duration::from_millis(500));
    let b = log_rows(&g);
    assert!(
        b.len() > a.len(),
        "log did not grow: {} -> {}",
        a.len(),
        b.len()
    );
    assert!(
        b.windows(2).all(|w| w[1] == w[0] + 1),
        "log sequence numbers not consecutive"
    );
    let before = status(&g).expect("fuzzyloop status --json");
    assert!(before["ticks"].as_u64().unwrap() > 500, "{before}");

    // SIGKILL the controller: systemd restarts it, the plant covers the gap with its safe state.
    let pid_before =
        g.sh("systemctl show -p MainPID --value fuzzyloop-controller@fuzzyloop.service");
    let t2 = Instant::now();
    assert!(g
        .exec(&[
            "systemctl",
            "kill",
            "-s",
            "SIGKILL",
            "fuzzyloop-controller@fuzzyloop.service"
        ])
        .status
        .success());
    let restart_time = wait_until("controller restart", Duration::from_secs(20), || {
        let pid = g.sh("systemctl show -p MainPID --value fuzzyloop-controller@fuzzyloop.service");
        let active = g.sh("systemctl is-active fuzzyloop-controller@fuzzyloop.service");
        pid.trim() != pid_before.trim() && pid.trim() != "0" && active.trim() == "active"
    });
    let _ = t2;
    let n_restarts =
        g.sh("systemctl show -p NRestarts --value fuzzyloop-controller@fuzzyloop.service");
    assert!(
        n_restarts.trim().parse::<u64>().unwrap_or(0) >= 1,
        "NRestarts = {n_restarts}"
    );
    // Misses were counted, the safe state was reached, and it is left again.
    wait_until("loop to resume", Duration::from_secs(20), || {
        status(&g).is_some_and(|s| {
            s["safe_state"] == false && s["safe_state_entries"].as_u64().unwrap_or(0) >= 1
        })
    });
    let after = status(&g).expect("status after restart");
    assert!(
        after["deadline_misses"].as_u64() > before["deadline_misses"].as_u64(),
        "{before} -> {after}"
    );
    let m1 = after["deadline_misses"].as_u64().unwrap();
    std::thread::sleep(Duration::from_secs(1));
    let later = status(&g).expect("status later");
    assert!(
        later["ticks"].as_u64() > after["ticks"].as_u64(),
        "loop stalled"
    );
    assert!(
        later["deadline_misses"].as_u64().unwrap() < m1 + 100,
        "still missing: {after} -> {later}"
    );

    // A hung controller (SIGSTOP: alive, not feeding WatchdogSec=1s) is killed and restarted.
    let restarts = |g: &Guest| {
        g.sh("systemctl show -p NRestarts --value fuzzyloop-controller@fuzzyloop.service")
            .trim()
            .parse::<u64>()
            .unwrap_or(0)
    };
    let r0 = restarts(&g);
    assert!(g
        .exec(&[
            "systemctl",
            "kill",
            "-s",
            "SIGSTOP",
            "fuzzyloop-controller@fuzzyloop.service"
        ])
        .status
        .success());
    let hung_restart = wait_until(
        "watchdog restart of a hung controller",
        Duration::from_secs(20),
        || {
            restarts(&g) > r0
                && g.sh("systemctl is-active fuzzyloop-controller@fuzzyloop.service")
                    .trim()
                    == "active"
        },
    );
    assert!(
        g.sh("journalctl --no-pager -u fuzzyloop-controller@fuzzyloop.service")
            .contains("Watchdog timeout"),
        "not restarted by the watchdog"
    );
    wait_until(
        "loop to resume after the hang",
        Duration::from_secs(20),
        || status(&g).is_some_and(|s| s["safe_state"] == false),
    );
    println!(
        "systemd: hung controller restarted by the watchdog after {:.2} s",
        hung_restart.as_secs_f64()
    );

    // Stop: clean shutdown with summaries in the journal and no shared memory left.
    let stop = g.exec(&["timeout", "40", "systemctl", "stop", "fuzzyloop.target"]);
    assert!(stop.status.success(), "{}", stderr(&stop));
    for u in units {
        let st = g.sh(&format!("systemctl is-active {u}"));
        assert_ne!(st.trim(), "active", "{u} still active");
        let failed = g.sh(&format!("systemctl is-failed {u}"));
        assert_ne!(
            failed.trim(),
            "failed",
            "{u} failed on stop:\n{}",
            journal(&g)
        );
    }
    let j = journal(&g);
    for needle in ["plant: ", "controller: ", "logger: "] {
        assert!(
            j.contains(needle),
            "no {needle:?} summary in the journal:\n{j}"
        );
    }
    // The services' iceoryx2 registry is theirs alone: owner fuzzyloop, no access for others.
    let reg = g.sh("stat -c '%a %U %G' /run/fuzzyloop/ipc");
    assert_eq!(
        reg.trim(),
        "750 fuzzyloop fuzzyloop",
        "registry permissions"
    );
    // iceoryx2's one global id counter (…global_mgmt) stays by design; nothing of a service may.
    let shm = g.sh("ls /dev/shm; ls /run/fuzzyloop/ipc/services 2>/dev/null");
    let ours: Vec<&str> = shm.lines().filter(|l| l.starts_with("fl")).collect();
    assert!(
        ours.iter().any(|l| l.ends_with(".global_mgmt")),
        "the services' shared memory uses the domain prefix fl<uid>_:\n{shm}"
    );
    let left: Vec<&str> = ours
        .into_iter()
        .filter(|l| !l.ends_with(".global_mgmt"))
        .collect();
    assert!(left.is_empty(), "shared memory left behind:\n{shm}");
    external_controller_under_the_units(&g, x.path(), &journal);
    println!(
        "systemd: boot {:.2} s, start target {:.2} s, controller restart after SIGKILL {:.2} s (RestartSec=200ms)",
        boot_time.as_secs_f64(),
        start_time.as_secs_f64(),
        restart_time.as_secs_f64()
    );
}

/// docs/interop.md "Writing a controller": an instance whose controller unit is disabled runs
/// plant and logger; the user's controller (the Rust example, as the service user, in a
/// transient unit) takes the controller's place, the loop runs on its commands (no safe state,
/// the log's rho_hat is the external law's 0), and the plant's end of run at `systemctl stop`
/// ends it with exit 0.
fn external_controller_under_the_units(g: &Guest, xdir: &Path, journal: &dyn Fn(&Guest) -> String) {
    // `cargo test` builds the examples beside the binaries.
    let example = bin("fuzzyloop")
        .parent()
        .expect("target dir")
        .join("examples/pd_controller");
    assert!(
        example.exists(),
        "{} missing: `cargo build --release --example pd_controller`",
        example.display()
    );
    std::fs::copy(&example, xdir.join("bin/pd_controller")).expect("copy the example");
    let peer = "/usr/local/bin/fuzzyloop-pd-controller";
    assert!(g
        .exec(&[
            "install",
            "-m",
            "755",
            "/srv/fuzzyloop-test/bin/pd_controller",
            peer
        ])
        .status
        .success());
    let ctl = "fuzzyloop-controller@fuzzyloop.service";
    assert!(g
        .exec(&["systemctl", "mask", "--runtime", ctl])
        .status
        .success());
    let start = g.exec(&["timeout", "40", "systemctl", "start", "fuzzyloop.target"]);
    assert!(
        start.status.success(),
        "start with the controller unit masked: {}\n{}",
        stderr(&start),
        journal(g)
    );
    assert_ne!(g.sh(&format!("systemctl is-active {ctl}")).trim(), "active");
    // The user's controller, as the service user in the services' domain, in a transient unit
    // that keeps its exit status.
    let run = g.exec(&[
        "systemd-run",
        "--unit=fuzzyloop-ext-peer",
        "--uid=fuzzyloop",
        "--gid=fuzzyloop",
        "-p",
        "RemainAfterExit=yes",
        "-p",
        "Environment=FUZZYLOOP_IPC_ROOT=/run/fuzzyloop/ipc",
        peer,
        "--instance",
        "fuzzyloop",
        "--config",
        "/etc/fuzzyloop/fuzzyloop.toml",
        "--no-rt",
        "--timeout",
        "30",
    ]);
    assert!(run.status.success(), "systemd-run: {}", stderr(&run));
    let peer_journal =
        |g: &Guest| g.sh("journalctl --no-pager -n 40 -u fuzzyloop-ext-peer.service 2>&1");
    // The loop runs on the peer's commands: ticks advance out of the safe state.
    wait_until(
        "the loop to run on the external controller",
        Duration::from_secs(20),
        || {
            status(g).is_some_and(|s| {
                s["safe_state"] == false && s["ticks"].as_u64().unwrap_or(0) > 1000
            })
        },
    );
    let t0 = status(g).expect("status");
    std::thread::sleep(Duration::from_secs(1));
    let t1 = status(g).expect("status");
    assert!(
        t1["ticks"].as_u64() > t0["ticks"].as_u64() && t1["safe_state"] == false,
        "{t0} -> {t1}\n{}\n{}",
        journal(g),
        peer_journal(g)
    );
    // The external law's rows: rho_hat is 0 (the built-in robust law's estimate is not), in
    // this start's segment (a logger's start opens a new one).
    let rho = g.sh(
        "f=$(ls -t /var/lib/fuzzyloop/fuzzyloop/log*.csv | head -1); c=$(head -1 $f | tr , '\\n' | grep -nx rho_hat | cut -d: -f1); tail -n 200 $f | cut -d, -f$c",
    );
    let rho: Vec<f64> = rho
        .split_whitespace()
        .map(|v| v.parse().unwrap_or(f64::NAN))
        .collect();
    assert!(
        rho.len() > 100 && rho.iter().all(|&v| v == 0.0),
        "rho_hat of the last rows (external law: 0): {rho:?}"
    );
    let stop = g.exec(&["timeout", "40", "systemctl", "stop", "fuzzyloop.target"]);
    assert!(stop.status.success(), "{}", stderr(&stop));
    // The plant's END_OF_RUN state at stop ends the peer with exit 0.
    wait_until("the peer to exit", Duration::from_secs(15), || {
        g.sh("systemctl show -p SubState --value fuzzyloop-ext-peer.service")
            .trim()
            == "exited"
    });
    let code = g.sh("systemctl show -p ExecMainStatus --value fuzzyloop-ext-peer.service");
    assert_eq!(code.trim(), "0", "peer exit status\n{}", peer_journal(g));
    let pj = peer_journal(g);
    assert!(
        pj.contains("pd_controller: ") && pj.contains(" commands"),
        "{pj}"
    );
    println!(
        "systemd: external controller under the units (controller unit masked): {} ticks, exit 0",
        t1["ticks"]
    );
}

/// Puts a file's owner, group and mode back on drop (the guest's prepare unit changes the
/// host's /dev/cpu_dma_latency through the bind mount).
struct QosRestore {
    path: std::path::PathBuf,
    uid: u32,
    gid: u32,
    mode: u32,
}

impl QosRestore {
    fn new(path: &std::path::Path) -> Self {
        use std::os::unix::fs::MetadataExt;
        let m = std::fs::metadata(path).expect("stat /dev/cpu_dma_latency");
        Self {
            path: path.to_path_buf(),
            uid: m.uid(),
            gid: m.gid(),
            mode: m.mode() & 0o7777,
        }
    }
}

impl Drop for QosRestore {
    fn drop(&mut self) {
        use std::os::unix::fs::PermissionsExt;
        let _ = std::os::unix::fs::chown(&self.path, Some(self.uid), Some(self.gid));
        let _ = std::fs::set_permissions(&self.path, std::fs::Permissions::from_mode(self.mode));
    }
}
