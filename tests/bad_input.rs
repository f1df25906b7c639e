//! Bad input gets a clear error and a non-zero exit, and leaves no shared memory behind.

mod common;

use common::*;
use std::process::Command;
use std::time::Duration;

const T: Duration = Duration::from_secs(30);

/// Creating a node anywhere removes what dead nodes left behind (iceoryx2's
/// `try_cleanup_dead_nodes` is global), so the test that looks at a killed process's leftovers
/// runs alone; the others run in parallel with each other.
static NODES: std::sync::RwLock<()> = std::sync::RwLock::new(());

fn shared() -> std::sync::RwLockReadGuard<'static, ()> {
    NODES.read().unwrap_or_else(|e| e.into_inner())
}

fn exclusive() -> std::sync::RwLockWriteGuard<'static, ()> {
    NODES.write().unwrap_or_else(|e| e.into_inner())
}

#[test]
fn invalid_config_is_rejected_naming_the_key() {
    let _nodes = shared();
    let dir = Scratch::new("badcfg");
    let cases = [
        (
            "[controller.robust]\ndelta1 = 0.0\n",
            "controller.robust.delta1",
        ),
        ("[timing]\nperiod = -1e-3\n", "timing.period"),
        ("[plant.motor]\ninertia = nan\n", "plant.motor.inertia"),
        (
            "[controller.robust]\nlambda = [20.0, 20.0]\n",
            "controller.robust.lambda",
        ),
        ("[controller]\nunknown_gain = 1.0\n", "unknown_gain"),
    ];
    for (i, (text, key)) in cases.iter().enumerate() {
        let path = dir.path().join(format!("c{i}.toml"));
        std::fs::write(&path, text).unwrap();
        for args in [
            vec!["run", "--quiet", "--config"],
            vec!["sim", "--no-plots", "--config"],
            vec!["config", "check"],
        ] {
            let out = run(
                Command::new(bin("fuzzyloop"))
                    .args(&args)
                    .arg(&path)
                    .current_dir(dir.path()),
                T,
            );
            assert!(!out.status.success(), "{args:?} accepted {text:?}");
            assert!(
                stderr(&out).contains(key),
                "{args:?} {text:?}: {}",
                stderr(&out)
            );
        }
        for svc in ["plant", "controller", "logger"] {
            let out = run(
                role_cmd(svc)
                    .arg("--config")
                    .arg(&path)
                    .arg("--run-dir")
                    .arg(dir.path()),
                T,
            );
            assert_eq!(
                out.status.code(),
                Some(2),
                "{svc} {text:?}: {}",
                stderr(&out)
            );
            assert!(stderr(&out).contains(key), "{svc}: {}", stderr(&out));
        }
    }
    let missing = run(
        Command::new(bin("fuzzyloop")).args(["sim", "--config", "/nonexistent/fuzzyloop.toml"]),
        T,
    );
    assert!(!missing.status.success());
    assert!(
        stderr(&missing).contains("/nonexistent/fuzzyloop.toml"),
        "{}",
        stderr(&missing)
    );
}

#[test]
fn a_second_instance_with_the_same_name_is_refused() {
    let _nodes = shared();
    let dir = Scratch::new("dup");
    let inst = instance("dup");
    let first = Guarded::spawn(
        role_cmd("controller")
            .args(["--instance", &inst, "--run-dir"])
            .arg(dir.path()),
    );
    wait_for_file(&dir.path().join("controller.ready"), T);

    let second = run(
        role_cmd("controller")
            .args(["--instance", &inst, "--run-dir"])
            .arg(dir.path().join("x")),
        T,
    );
    assert!(!second.status.success());
    assert!(
        stderr(&second).contains("already has a running controller"),
        "{}",
        stderr(&second)
    );

    let out = dir.path().join("runs");
    let run_cmd = run(
        Command::new(bin("fuzzyloop"))
            .args([
                "run",
                "--quiet",
                "--duration",
                "1s",
                "--instance",
                &inst,
                "--out",
            ])
            .arg(&out),
        T,
    );
    assert!(!run_cmd.status.success());
    assert!(
        stderr(&run_cmd).contains("already running"),
        "{}",
        stderr(&run_cmd)
    );

    // SIGTERM: clean exit with a summary, and nothing left in shared memory.
    first.signal(libc::SIGTERM);
    let done = first.wait(T);
    assert!(done.status.success(), "{}", stderr(&done));
    assert!(dir.path().join("controller.json").exists());
    assert_eq!(services_of(&inst), Vec::<String>::new());
}

#[test]
fn a_lone_copy_of_the_executable_runs_the_whole_loop() {
    let _nodes = shared();
    // Issue 8: `fuzzyloop run` used to need three more binaries next to it. One file, alone in
    // a directory, now is the whole loop.
    let dir = Scratch::new("lone");
    let lonely = dir.path().join("bin").join("fuzzyloop");
    std::fs::create_dir_all(lonely.parent().unwrap()).unwrap();
    std::fs::copy(bin("fuzzyloop"), &lonely).unwrap();
    let inst = instance("lone");
    let out = run_ok(
        &mut loop_run(&lonely, &inst, "1s", &dir.path().join("runs")),
        T,
    );
    let report = String::from_utf8_lossy(&out.stdout);
    assert!(report.contains("1000 of 1000 planned"), "{report}");
    assert_eq!(
        std::fs::read_dir(lonely.parent().unwrap()).unwrap().count(),
        1,
        "nothing but the executable is needed"
    );
    assert_eq!(services_of(&inst), Vec::<String>::new());
}

#[test]
fn processes_of_different_builds_refuse_each_other_naming_both() {
    let _nodes = shared();
    // Two builds without building twice: FUZZYLOOP_BUILD_ID overrides the build id at run time.
    let dir = Scratch::new("skew");
    let inst = instance("skew");
    let (a, b) = ("0.0.1+aaaaaaaaaaaa", "0.0.2+bbbbbbbbbbbb-dirty");
    let controller = Guarded::spawn(
        role_cmd("controller")
            .env("FUZZYLOOP_BUILD_ID", a)
            .args(["--instance", &inst, "--run-dir"])
            .arg(dir.path()),
    );
    wait_for_file(&dir.path().join("controller.ready"), T);
    for role in ["plant", "logger"] {
        let out = run(
            role_cmd(role)
                .env("FUZZYLOOP_BUILD_ID", b)
                .args(["--instance", &inst, "--duration", "1s", "--run-dir"])
                .arg(dir.path().join(role)),
            T,
        );
        assert!(!out.status.success(), "{role} of build {b} was accepted");
        let e = stderr(&out);
        assert!(
            e.contains(a)
                && e.contains(b)
                && e.contains("install one build for all three processes")
                && e.contains("restart the whole instance"),
            "{role}: {e}"
        );
    }
    // Without the override a process declares the build it was compiled as.
    let out = run(
        role_cmd("plant")
            .env_remove("FUZZYLOOP_BUILD_ID")
            .args(["--instance", &inst, "--duration", "1s", "--run-dir"])
            .arg(dir.path().join("plain")),
        T,
    );
    assert!(!out.status.success());
    let e = stderr(&out);
    assert!(e.contains(a) && e.contains(fuzzyloop_ipc::BUILD_ID), "{e}");
    // The refused processes changed nothing: the controller still stops cleanly.
    controller.signal(libc::SIGTERM);
    let done = controller.wait(T);
    assert!(done.status.success(), "{}", stderr(&done));
    assert_eq!(services_of(&inst), Vec::<String>::new());
}

#[test]
fn dimension_mismatch_is_refused_with_both_sizes() {
    let _nodes = shared();
    // This test process plays a plant built for n = 2 over real iceoryx2; the real controller
    // process (n = 1) must refuse it by name.
    let dir = Scratch::new("dof");
    let inst = instance("dof");
    let i = fuzzyloop_ipc::Instance::new(&inst).unwrap();
    let node = i.node(fuzzyloop_ipc::Role::Plant).unwrap();
    let ports = i.plant_ports::<2>(&node, 64).unwrap();
    let out = run(
        role_cmd("controller")
            .args(["--instance", &inst, "--run-dir"])
            .arg(dir.path()),
        T,
    );
    assert!(!out.status.success());
    let e = stderr(&out);
    assert!(e.contains("n = 2") && e.contains("n = 1"), "{e}");
    drop(ports);
    drop(node);
    assert_eq!(services_of(&inst), Vec::<String>::new());
}

#[test]
fn unwritable_dev_shm_is_a_clear_error() {
    let _nodes = shared();
    // A private mount namespace with a read-only /dev/shm (needs root and unshare).
    if !(is_root() && have("unshare")) {
        skip("needs root and util-linux unshare to mount a read-only /dev/shm in a private namespace");
        return;
    }
    let dir = Scratch::new("shm");
    let script = format!(
        "mount -t tmpfs -o ro tmpfs /dev/shm && exec {} controller --instance {} --run-dir {}",
        bin("fuzzyloop").display(),
        instance("shm"),
        dir.path().display()
    );
    let out = run(
        Command::new("unshare").args(["--mount", "--propagation", "private", "sh", "-c", &script]),
        T,
    );
    assert!(!out.status.success());
    assert!(stderr(&out).contains("/dev/shm"), "{}", stderr(&out));
}

#[test]
fn leftovers_of_a_killed_process_are_cleaned_at_start() {
    let _nodes = exclusive();
    let dir = Scratch::new("stale");
    let inst = instance("stale");
    let victim = Guarded::spawn(
        role_cmd("controller")
            .args(["--instance", &inst, "--run-dir"])
            .arg(dir.path()),
    );
    wait_for_file(&dir.path().join("controller.ready"), T);
    victim.signal(libc::SIGKILL);
    let _ = victim.wait(T);
    assert!(
        !services_of(&inst).is_empty(),
        "SIGKILL should leave the services registered"
    );
    // A new run on the same instance cleans the dead node up and works.
    run_ok(&mut loop_run(&bin("fuzzyloop"), &inst, "1s", dir.path()), T);
    assert_eq!(services_of(&inst), Vec::<String>::new());
}

/// A logger whose run directory is a `size` tmpfs (a private mount namespace) with `config`
/// runs into a full disk; returns the scratch dir and its `out` (the logs copied there), or
/// None when this machine cannot mount one.
fn full_disk(tag: &str, size: &str, config: &str) -> Option<(Scratch, std::path::PathBuf)> {
    if !(is_root() && have("unshare")) {
        skip("needs root and util-linux unshare to mount a small tmpfs in a private namespace");
        return None;
    }
    let dir = Scratch::new(tag);
    let small = dir.path().join("small");
    let out = dir.path().join("out");
    std::fs::create_dir_all(&small).unwrap();
    std::fs::create_dir_all(&out).unwrap();
    let cfg = dir.path().join("logger.toml");
    std::fs::write(&cfg, config).unwrap();
    let inst = instance(tag);
    let script = format!(
        "mount -t tmpfs -o size={size} tmpfs {small}
         {fl} logger --instance {inst} --config {cfg} --run-dir {small} 2> {out}/logger.err & L=$!
         while [ ! -e {small}/logger.ready ]; do sleep 0.01; done
         {fl} controller --instance {inst} --run-dir {out} 2> {out}/ctrl.err &
         while [ ! -e {out}/controller.ready ]; do sleep 0.01; done
         {fl} plant --instance {inst} --run-dir {out} --duration 3s 2> {out}/plant.err; echo $? > {out}/plant.rc
         wait $L; echo $? > {out}/logger.rc
         wait
         cp {small}/log.* {out}/",
        small = small.display(),
        out = out.display(),
        cfg = cfg.display(),
        fl = bin("fuzzyloop").display(),
    );
    let o = run(
        Command::new("unshare").args(["--mount", "--propagation", "private", "sh", "-c", &script]),
        T,
    );
    assert!(o.status.success(), "{}", stderr(&o));
    let read = |f: &str| std::fs::read_to_string(out.join(f)).unwrap_or_default();
    // The loop itself never noticed: the plant ran its 3 s and exited 0.
    assert_eq!(read("plant.rc").trim(), "0", "plant: {}", read("plant.err"));
    // The logger says what happened and what to do, and exits non-zero.
    assert_ne!(read("logger.rc").trim(), "0");
    let e = read("logger.err");
    assert!(
        e.contains("No space left") && e.contains("free disk space"),
        "{e}"
    );
    // The log holds only whole rows: header + rows, every line with all fields, seq 0, 1, 2, ...
    let log = read("log.csv");
    assert!(log.ends_with('\n'));
    let lines: Vec<&str> = log.lines().collect();
    assert!(lines.len() > 100, "only {} lines", lines.len());
    let width = lines[0].split(',').count();
    for (i, l) in lines.iter().enumerate().skip(1) {
        assert_eq!(l.split(',').count(), width, "line {i} is cut: {l:?}");
        assert_eq!(
            l.split(',').next().unwrap().parse::<usize>().unwrap(),
            i - 1
        );
    }
    assert_eq!(services_of(&inst), Vec::<String>::new());
    Some((dir, out))
}

#[test]
fn a_full_disk_stops_the_logger_cleanly_and_leaves_whole_rows() {
    let _nodes = shared();
    let Some((_dir, out)) = full_disk("full", "200k", "[logging]\nformat = \"csv\"\n") else {
        return;
    };
    assert!(
        !out.join("log.mcap").exists(),
        "MCAP with logging.format = \"csv\""
    );
}

/// The same with the MCAP beside the CSV: it is cut back to its last whole chunk (no record
/// cut, readable by an independent reader), periods 0, 1, 2, … as far as the CSV's or less.
#[test]
fn a_full_disk_leaves_a_readable_mcap_of_whole_records() {
    let _nodes = shared();
    let Some((dir, out)) = full_disk("fullmcap", "400k", "[logging]\nformat = \"both\"\n") else {
        return;
    };
    let ok = Command::new("python3")
        .args(["-c", "import mcap"])
        .output()
        .map(|o| o.status.success())
        .unwrap_or(false);
    assert!(
        ok,
        "the Python package \"mcap\" is missing: run `python3 -m pip install mcap` (.ci/run does)"
    );
    let json = dir.path().join("mcap.jsonl");
    run_ok(
        Command::new("python3")
            .arg(std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("tests/py/read_mcap.py"))
            .arg(&json)
            .arg(out.join("log.mcap")),
        T,
    );
    let f: serde_json::Value =
        serde_json::from_str(std::fs::read_to_string(&json).unwrap().trim()).unwrap();
    assert_eq!(f["whole_records"], true, "a record was cut: {}", f["file"]);
    // Cut, not finished: no footer, the reader reads to the end of the last whole chunk.
    assert_eq!(f["footer"], false);
    assert!(
        f["schemas"]["fuzzyloop.State"].is_object(),
        "{}",
        f["schemas"]
    );
    let csv_rows = std::fs::read_to_string(out.join("log.csv"))
        .unwrap()
        .lines()
        .count()
        - 1;
    let ks: Vec<u64> = f["messages"]
        .as_array()
        .unwrap()
        .iter()
        .filter(|m| m[3].get("friction").is_some())
        .map(|m| m[3]["k"].as_u64().unwrap())
        .collect();
    assert!(!ks.is_empty(), "no state in the MCAP");
    assert!(
        ks.len() <= csv_rows,
        "{} MCAP states, {csv_rows} CSV rows",
        ks.len()
    );
    assert_eq!(ks, (0..ks.len() as u64).collect::<Vec<_>>());
}
