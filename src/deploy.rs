//! `fuzzyloop install-units` and `fuzzyloop status`.

use anyhow::{bail, Context, Result};
use fuzzyloop_config::Config;
use fuzzyloop_ipc::{Instance, Role};
use fuzzyloop_samples::{CoarseHistogram, LoopStatus};
use std::path::{Path, PathBuf};
use std::process::Command;
use std::time::{Duration, Instant};

/// The unit files, embedded so that an installed binary can install them.
pub const UNITS: &[(&str, &str)] = &[
    (
        "fuzzyloop-plant@.service",
        include_str!("../services/systemd/fuzzyloop-plant@.service"),
    ),
    (
        "fuzzyloop-controller@.service",
        include_str!("../services/systemd/fuzzyloop-controller@.service"),
    ),
    (
        "fuzzyloop-logger@.service",
        include_str!("../services/systemd/fuzzyloop-logger@.service"),
    ),
    (
        "fuzzyloop-bridge@.service",
        include_str!("../services/systemd/fuzzyloop-bridge@.service"),
    ),
    (
        "fuzzyloop-prepare.service",
        include_str!("../services/systemd/fuzzyloop-prepare.service"),
    ),
    (
        "fuzzyloop@.target",
        include_str!("../services/systemd/fuzzyloop@.target"),
    ),
    (
        "fuzzyloop.target",
        include_str!("../services/systemd/fuzzyloop.target"),
    ),
];

/// The one executable; the units start it under the role names (`ExecStart=@…/fuzzyloop
/// fuzzyloop-plant …`).
const BINARY: &str = "fuzzyloop";

/// The bridge's executable (crates/bridge), installed beside [`BINARY`] when built.
const BRIDGE: &str = "fuzzyloop-bridge";

/// Symlinks to it in PREFIX/bin, for people who type the role names (`fuzzyloop-plant
/// --help`). They also replace separate role binaries of an earlier install, which would
/// otherwise stay behind as another build.
const ROLE_LINKS: &[&str] = &[
    "fuzzyloop-plant",
    "fuzzyloop-controller",
    "fuzzyloop-logger",
];

/// Where things go.
pub struct InstallOptions {
    /// The executable goes to `<prefix>/bin` (units reference /usr/local/bin; another prefix
    /// is rewritten into the units).
    pub prefix: PathBuf,
    /// Unit directory.
    pub unit_dir: PathBuf,
    /// Config directory (gets `<instance>.toml` with the defaults unless present).
    pub config_dir: PathBuf,
    /// Instance whose config is written.
    pub instance: String,
    /// Create the `fuzzyloop` system user if missing.
    pub create_user: bool,
}

fn copy_atomic(from: &Path, to: &Path, mode: u32) -> Result<()> {
    use std::os::unix::fs::PermissionsExt;
    let tmp = to.with_extension("fuzzyloop-new");
    std::fs::copy(from, &tmp)
        .with_context(|| format!("cannot copy {} to {}", from.display(), tmp.display()))?;
    std::fs::set_permissions(&tmp, std::fs::Permissions::from_mode(mode))?;
    // rename: a running binary keeps its old inode, the next start gets the new one.
    std::fs::rename(&tmp, to).with_context(|| format!("cannot install {}", to.display()))
}

/// `link` -> `target` (relative), atomically replacing whatever `link` was.
fn symlink_atomic(target: &str, link: &Path) -> Result<()> {
    let tmp = link.with_extension("fuzzyloop-new");
    let _ = std::fs::remove_file(&tmp);
    std::os::unix::fs::symlink(target, &tmp)
        .with_context(|| format!("cannot create symlink {}", tmp.display()))?;
    std::fs::rename(&tmp, link).with_context(|| format!("cannot install {}", link.display()))
}

/// The deploy guide the units' `Documentation=` points at (installed with them).
const DEPLOY_DOC: &str = include_str!("../docs/deploy.md");

/// Whether systemd's system manager loads units from `dir` (systemd.unit(5), "System Unit
/// Search Path"; a unit elsewhere must be linked in).
fn systemd_reads(dir: &Path) -> bool {
    const SEARCH: &[&str] = &[
        "/etc/systemd/system",
        "/etc/systemd/system.control",
        "/run/systemd/system",
        "/run/systemd/system.control",
        "/run/systemd/transient",
        "/run/systemd/generator",
        "/usr/local/lib/systemd/system",
        "/usr/lib/systemd/system",
        "/lib/systemd/system",
    ];
    let dir = dir.canonicalize().unwrap_or_else(|_| dir.to_path_buf());
    SEARCH.iter().any(|s| {
        Path::new(s)
            .canonicalize()
            .unwrap_or_else(|_| PathBuf::from(s))
            == dir
    })
}

/// Install the executable (+ role-name symlinks), units and a default config.
pub fn install(o: &InstallOptions) -> Result<()> {
    // The running image itself (/proc/self/exe), so what is installed is the build that is
    // installing, even if its file was replaced meanwhile.
    let here = std::env::current_exe().context("cannot find this executable")?;
    let bin_dir = o.prefix.join("bin");
    for d in [&bin_dir, &o.unit_dir, &o.config_dir] {
        std::fs::create_dir_all(d).with_context(|| format!("cannot create {}", d.display()))?;
    }
    let installed = bin_dir.join(BINARY);
    let from = if Path::new("/proc/self/exe").exists() {
        PathBuf::from("/proc/self/exe")
    } else {
        here.clone()
    };
    copy_atomic(&from, &installed, 0o755)?;
    println!(
        "installed {} (build {})",
        installed.display(),
        fuzzyloop_ipc::BUILD_ID
    );
    // The bridge (docs/multihost.md) is its own executable: installed when it was built
    // beside this one (`cargo build --release -p fuzzyloop-bridge`).
    if let Some(b) = here
        .parent()
        .map(|d| d.join(BRIDGE))
        .filter(|b| b.is_file())
    {
        let to = bin_dir.join(BRIDGE);
        copy_atomic(&b, &to, 0o755)?;
        println!("installed {}", to.display());
    }
    for link in ROLE_LINKS {
        let path = bin_dir.join(link);
        symlink_atomic(BINARY, &path)?;
        println!("installed {} -> {BINARY}", path.display());
    }
    // The units' Documentation= names the deploy guide: install it where they say.
    let doc_dir = o.prefix.join("share/doc/fuzzyloop");
    std::fs::create_dir_all(&doc_dir)
        .with_context(|| format!("cannot create {}", doc_dir.display()))?;
    let doc = doc_dir.join("deploy.md");
    std::fs::write(&doc, DEPLOY_DOC).with_context(|| format!("cannot write {}", doc.display()))?;
    println!("installed {}", doc.display());
    let bin_str = bin_dir.display().to_string();
    for (name, text) in UNITS {
        let text = text
            .replace(
                "/usr/local/share/doc/fuzzyloop",
                &doc_dir.display().to_string(),
            )
            .replace("/usr/local/bin", &bin_str)
            .replace("/etc/fuzzyloop", &o.config_dir.display().to_string());
        let path = o.unit_dir.join(name);
        std::fs::write(&path, text).with_context(|| format!("cannot write {}", path.display()))?;
        println!("installed {}", path.display());
    }
    let cfg_path = o.config_dir.join(format!("{}.toml", o.instance));
    if cfg_path.exists() {
        Config::load(&cfg_path)
            .with_context(|| format!("existing {} is invalid", cfg_path.display()))?;
        println!("kept      {}", cfg_path.display());
    } else {
        let mut cfg = Config::default();
        cfg.ipc.instance = o.instance.clone();
        std::fs::write(
            &cfg_path,
            format!(
                "# fuzzyloop instance {}: see `fuzzyloop config print`\n{}",
                o.instance,
                cfg.to_toml_string()
            ),
        )
        .with_context(|| format!("cannot write {}", cfg_path.display()))?;
        println!("installed {}", cfg_path.display());
    }
    if o.create_user {
        let exists = Command::new("getent")
            .args(["passwd", "fuzzyloop"])
            .output()
            .map(|o| o.status.success())
            .unwrap_or(false);
        if !exists {
            let st = Command::new("useradd")
                .args([
                    "--system",
                    "--no-create-home",
                    "--home-dir",
                    "/nonexistent",
                    "--shell",
                    "/usr/sbin/nologin",
                    "fuzzyloop",
                ])
                .status()
                .context("cannot run useradd")?;
            if !st.success() {
                bail!(
                    "useradd fuzzyloop failed ({st}); create the user yourself or pass --no-user"
                );
            }
            println!("created system user fuzzyloop");
        }
    }
    if systemd_reads(&o.unit_dir) {
        println!("next: systemctl daemon-reload && systemctl start fuzzyloop.target   (other instances: fuzzyloop@NAME.target with {}/NAME.toml)", o.config_dir.display());
    } else {
        println!(
            "next: systemd does not read {} (it reads /etc/systemd/system, /run/systemd/system, /usr/lib/systemd/system ...): \
             install again with --unit-dir /etc/systemd/system, or `systemctl link` each unit file of that folder, then \
             systemctl daemon-reload && systemctl start fuzzyloop.target",
            o.unit_dir.display()
        );
    }
    Ok(())
}

/// The domains `status` and `status --list` look into ([`fuzzyloop_ipc::Domain::visible`]),
/// never none: its warnings go to stderr, and with no domain left the error names why.
fn visible_domains(ipc_root: Option<&std::path::Path>) -> Result<Vec<fuzzyloop_ipc::Domain>> {
    let (domains, warnings) = fuzzyloop_ipc::Domain::visible(ipc_root);
    for w in &warnings {
        eprintln!("warning: {w}");
    }
    if domains.is_empty() {
        bail!(
            "no domain to look into ({}); name one with --ipc-root DIR",
            warnings.join("; ")
        );
    }
    Ok(domains)
}

/// Print the live counters of a running instance, read over iceoryx2.
pub fn status(
    instance: &str,
    json: bool,
    timeout: Duration,
    watch: Option<Duration>,
    ipc_root: Option<&std::path::Path>,
) -> Result<()> {
    // The caller's own domain and the units' (/run/fuzzyloop/ipc), or the one named: never
    // another user's loop unasked (issue 24, item 3). The first with its plant running.
    let domains = visible_domains(ipc_root)?;
    let first = domains[0].clone();
    let inst = domains
        .into_iter()
        .filter_map(|d| Instance::in_domain(instance, d).ok())
        .find(|i| i.running(Role::Plant).is_some())
        .map_or_else(|| Instance::in_domain(instance, first), Ok)?;
    let pids = role_pids(&inst);
    if pids[0].1.is_none() {
        bail!(
            "instance {instance:?} has no running plant in {} (processes: {}); `fuzzyloop status --list` shows the running instances",
            inst.domain().describe(),
            describe(&pids)
        );
    }
    // iceoryx2 creates its shared memory readable by the creating user only. A root caller
    // (sudo fuzzyloop status) takes the plant's user and group before connecting, so the plant
    // can connect back to our subscriber.
    if let Some(pid) = pids[0].1 {
        adopt_owner_of(pid)?;
    }
    let node = inst.node(Role::Monitor)?;
    let sub = inst.status_subscriber(&node)?;
    // --watch ends on Ctrl-C (exit 0) or when the plant is gone.
    let term = match watch {
        Some(_) => Some(fuzzyloop_rt::Termination::install()?),
        None => None,
    };
    loop {
        let start = Instant::now();
        let status = loop {
            let mut latest = None;
            while let Ok(Some(s)) = sub.receive() {
                latest = Some(*s);
            }
            if let Some(s) = latest {
                break s;
            }
            if term.is_some_and(|t| t.requested()) {
                return Ok(());
            }
            if start.elapsed() > timeout {
                if watch.is_some() && inst.running(Role::Plant).is_none() {
                    eprintln!("instance {instance:?}: the plant has stopped");
                    return Ok(());
                }
                bail!("instance {instance:?}: no status from the plant within {timeout:?} (is it still waiting for its controller?)");
            }
            std::thread::sleep(Duration::from_millis(20));
        };
        let pids = role_pids(&inst);
        if watch.is_some() && pids[0].1.is_none() {
            // A sample still queued when the plant ended is its past, not its state: printed
            // beside "plant not running" it read as a live count that had stopped short.
            eprintln!(
                "instance {instance:?}: the plant has stopped (its last sample: tick {})",
                status.ticks
            );
            return Ok(());
        }
        match (json, watch.is_some()) {
            // One JSON object per line while watching (a stream a program can read line by line).
            (true, true) => println!(
                "{}",
                serde_json::to_string(&status_json(instance, &inst, &pids, &status))?
            ),
            (true, false) => println!(
                "{}",
                serde_json::to_string_pretty(&status_json(instance, &inst, &pids, &status))?
            ),
            (false, _) => print!("{}", status_text(instance, &inst, &pids, &status)),
        }
        let Some(every) = watch else {
            return Ok(());
        };
        use std::io::Write;
        std::io::stdout().flush()?;
        let until = Instant::now() + every;
        while Instant::now() < until {
            if term.is_some_and(|t| t.requested()) {
                return Ok(());
            }
            std::thread::sleep(Duration::from_millis(20).min(every));
        }
    }
}

/// PIDs of the three roles of an instance (None: not running).
fn role_pids(inst: &Instance) -> Vec<(&'static str, Option<i32>)> {
    [
        ("plant", Role::Plant),
        ("controller", Role::Controller),
        ("logger", Role::Logger),
    ]
    .iter()
    .map(|(n, r)| (*n, inst.running(*r)))
    .collect()
}

/// `status --list`: the instances iceoryx2's service discovery finds, with their processes.
pub fn list(json: bool, ipc_root: Option<&std::path::Path>) -> Result<()> {
    let domains = visible_domains(ipc_root)?;
    let found = Instance::discover_in(&domains);
    // (instance, role PIDs, number of services, whose domain)
    type Row<'a> = (String, Vec<(&'a str, Option<i32>)>, usize, String, String);
    let rows: Vec<Row> = found
        .iter()
        .map(|(i, services)| {
            (
                i.name().to_string(),
                role_pids(i),
                services.len(),
                i.domain().describe(),
                i.domain().root().display().to_string(),
            )
        })
        .collect();
    if json {
        let v: Vec<serde_json::Value> = rows
            .iter()
            .map(|(name, pids, services, _, root)| {
                serde_json::json!({
                    "instance": name,
                    "domain": root,
                    "running": pids.iter().any(|(_, p)| p.is_some()),
                    "pids": pids.iter().map(|(n, p)| (n.to_string(), serde_json::json!(p))).collect::<serde_json::Map<_, _>>(),
                    "services": services,
                })
            })
            .collect();
        println!("{}", serde_json::to_string_pretty(&v)?);
        return Ok(());
    }
    if rows.is_empty() {
        println!(
            "no fuzzyloop instance has services in {}",
            domains
                .iter()
                .map(|d| d.describe())
                .collect::<Vec<_>>()
                .join(", ")
        );
    }
    for (name, pids, services, whose, _) in &rows {
        let running = pids.iter().any(|(_, p)| p.is_some());
        println!(
            "{name}  [{whose}]  {}  ({services} services){}",
            describe(pids),
            if running {
                ""
            } else {
                "  no live process: leftovers, removed by the next run of this instance"
            }
        );
    }
    Ok(())
}

/// The quantiles a status shows, from the plant's coarse histogram (computed here, by the
/// monitor, not in the plant's real-time thread).
const STATUS_QUANTILES: [(&str, f64); 3] = [("p50", 0.5), ("p99", 0.99), ("p99_9", 0.999)];

/// What the quantiles of a status are.
const QUANTILE_NOTE: &str = "p50/p99/p99_9 are upper edges of the plant's coarse histogram \
buckets (8 per octave from 1 us), computed by this monitor: at most one bucket (12.5 %) above \
the true quantile from 8 us up; max is exact";

/// Planned ticks of a status, None when the plant runs until stopped.
fn planned(s: &LoopStatus) -> Option<u64> {
    (s.planned_ticks != 0 && s.planned_ticks != u64::MAX).then_some(s.planned_ticks)
}

fn status_json(
    instance: &str,
    inst: &Instance,
    pids: &[(&str, Option<i32>)],
    s: &LoopStatus,
) -> serde_json::Value {
    let q = |h: &CoarseHistogram| {
        let mut m = serde_json::Map::new();
        m.insert("count".into(), h.count().into());
        for (name, q) in STATUS_QUANTILES {
            m.insert(name.into(), h.quantile(q).into());
        }
        m.insert("max".into(), h.max_ns.into());
        serde_json::Value::Object(m)
    };
    serde_json::json!({
        "instance": instance,
        "domain": inst.domain().root().display().to_string(),
        "domain_owner_uid": inst.domain().owner_uid(),
        "pids": pids.iter().map(|(n, p)| (n.to_string(), serde_json::json!(p))).collect::<serde_json::Map<_, _>>(),
        "dof": s.header.dof,
        "ticks": s.ticks,
        "planned_ticks": planned(s),
        "deadline_misses": s.misses,
        "safe_state": s.safe_state != 0,
        "safe_state_entries": s.safe_state_entries,
        "refused_commands": s.refused_commands,
        "drive_limited_periods": s.drive_limited_periods,
        "substep_budget_periods": s.substep_budget_periods,
        "response_ns": q(&s.response),
        "wakeup_ns": q(&s.wakeup),
        "quantiles": QUANTILE_NOTE,
    })
}

fn status_text(
    instance: &str,
    inst: &Instance,
    pids: &[(&str, Option<i32>)],
    s: &LoopStatus,
) -> String {
    let us = |v: u64| format!("{:.1}", v as f64 / 1e3);
    let q = |h: &CoarseHistogram| {
        if h.count() == 0 {
            return "none yet".to_string();
        }
        let mut line = String::new();
        for (name, q) in STATUS_QUANTILES {
            let name = name.replace('_', ".");
            line += &format!("{name} <= {} us  ", us(h.quantile(q)));
        }
        line + &format!("max {} us", us(h.max_ns))
    };
    let of = planned(s).map_or_else(|| " (until stopped)".to_string(), |p| format!(" of {p}"));
    let mut out = format!(
        "instance {instance} (n = {}) in {}: {}\n",
        s.header.dof,
        inst.domain().describe(),
        describe(pids)
    );
    out += &format!(
        "  ticks {}{of}  deadline misses {}  safe state {} (entered {} {})\n",
        s.ticks,
        s.misses,
        if s.safe_state != 0 { "ON" } else { "off" },
        s.safe_state_entries,
        if s.safe_state_entries == 1 {
            "time"
        } else {
            "times"
        }
    );
    out += &format!(
        "  refused commands {}  drive-limited periods {}  over the substep budget {}\n",
        s.refused_commands, s.drive_limited_periods, s.substep_budget_periods
    );
    out += &format!("  response latency  {}\n", q(&s.response));
    out += &format!("  wake-up           {}\n", q(&s.wakeup));
    out += "  (quantiles: bucket upper edges, at most 12.5 % high; max exact)\n";
    out
}

fn adopt_owner_of(pid: i32) -> Result<()> {
    if !rustix::process::geteuid().is_root() {
        return Ok(());
    }
    let text = std::fs::read_to_string(format!("/proc/{pid}/status")).unwrap_or_default();
    let id = |key: &str| -> Option<u32> {
        text.lines()
            .find(|l| l.starts_with(key))?
            .split_whitespace()
            .nth(1)?
            .parse()
            .ok()
    };
    let (Some(uid), Some(gid)) = (id("Uid:"), id("Gid:")) else {
        return Ok(());
    };
    if uid == 0 {
        return Ok(());
    }
    // Stays libc (issue 26): rustix offers only the per-thread system calls
    // (`set_thread_uid`), while POSIX setuid/setgid change every thread of the process, which
    // glibc's wrappers do.
    // SAFETY: setgid before setuid, both checked.
    if unsafe { libc::setgid(gid) } != 0 || unsafe { libc::setuid(uid) } != 0 {
        bail!(
            "cannot switch to the loop's user (uid {uid}): {}",
            std::io::Error::last_os_error()
        );
    }
    Ok(())
}

fn describe(pids: &[(&str, Option<i32>)]) -> String {
    pids.iter()
        .map(|(n, p)| {
            format!(
                "{n} {}",
                p.map(|p| format!("pid {p}"))
                    .unwrap_or_else(|| "not running".into())
            )
        })
        .collect::<Vec<_>>()
        .join(", ")
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn status_quantiles_come_from_the_coarse_histograms_and_say_so() {
        let mut s = LoopStatus::new::<1>(u64::MAX);
        s.ticks = 1000;
        for us in 1..=1000u64 {
            s.response.record(us * 1000);
        }
        let pids = [("plant", Some(1)), ("controller", None), ("logger", None)];
        let inst = Instance::new("x").unwrap();
        let v = status_json("x", &inst, &pids, &s);
        assert!(v["planned_ticks"].is_null(), "{v}");
        assert_eq!(v["response_ns"]["count"], 1000);
        assert_eq!(v["response_ns"]["max"], 1_000_000);
        let p99 = v["response_ns"]["p99"].as_u64().unwrap();
        assert!((990_000..=1_000_000).contains(&p99), "{v}");
        assert_eq!(v["wakeup_ns"]["count"], 0);
        assert!(v["quantiles"].as_str().unwrap().contains("upper edges"));
        let t = status_text("x", &inst, &pids, &s);
        assert!(t.contains("in domain "), "{t}");
        assert!(t.contains("ticks 1000 (until stopped)"), "{t}");
        assert!(t.contains("wake-up           none yet"), "{t}");
        assert!(t.contains("safe state off (entered 0 times)"), "{t}");
        assert!(t.contains("response latency  p50 <= "), "{t}");
        assert!(t.contains("p99.9 <= "), "{t}");
    }
}
