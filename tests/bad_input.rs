//! Bad input gets a clear error and a non-zero exit, and leaves no shared memory behind.

mod common;

use common::*;
use std::process::Command;
use std::time::Duration;

const T: Duration = Duration::from_secs(30);

#[test]
fn invalid_config_is_rejected_naming_the_key() {
    let dir = Scratch::new("badcfg");
    let cases = [
        ("[controller]\ndelta1 = 0.0\n", "controller.delta1"),
        ("[timing]\nperiod = -1e-3\n", "timing.period"),
        ("[plant]\ninertia = nan\n", "plant.inertia"),
        ("[controller]\nlambda = [20.0, 20.0]\n", "controller.lambda"),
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
        for svc in [
            "fuzzyloop-plant",
            "fuzzyloop-controller",
            "fuzzyloop-logger",
        ] {
            let out = run(
                Command::new(bin(svc))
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
    let dir = Scratch::new("dup");
    let inst = instance("dup");
    let first = Guarded::spawn(
        Command::new(bin("fuzzyloop-controller"))
            .args(["--instance", &inst, "--run-dir"])
            .arg(dir.path()),
    );
    wait_for_file(&dir.path().join("controller.ready"), T);

    let second = run(
        Command::new(bin("fuzzyloop-controller"))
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
fn missing_service_binaries_are_named() {
    let dir = Scratch::new("nobin");
    let lonely = dir.path().join("fuzzyloop");
    std::fs::copy(bin("fuzzyloop"), &lonely).unwrap();
    let out = run(
        Command::new(&lonely)
            .args(["run", "--quiet", "--duration", "1s", "--out"])
            .arg(dir.path()),
        T,
    );
    assert!(!out.status.success());
    let e = stderr(&out);
    assert!(
        e.contains("fuzzyloop-logger")
            && e.contains("not found")
            && e.contains("cargo build --release"),
        "{e}"
    );
}

#[test]
fn dimension_mismatch_is_refused_with_both_sizes() {
    // This test process plays a plant built for n = 2 over real iceoryx2; the real controller
    // binary (n = 1) must refuse it by name.
    let dir = Scratch::new("dof");
    let inst = instance("dof");
    let i = fuzzyloop_ipc::Instance::new(&inst).unwrap();
    let node = i.node(fuzzyloop_ipc::Role::Plant).unwrap();
    let ports = i.plant_ports::<2>(&node, 64).unwrap();
    let out = run(
        Command::new(bin("fuzzyloop-controller"))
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
    // A private mount namespace with a read-only /dev/shm (needs root and unshare).
    let root = unsafe { libc::geteuid() } == 0;
    let have_unshare = Command::new("unshare")
        .arg("--version")
        .output()
        .map(|o| o.status.success())
        .unwrap_or(false);
    if !root || !have_unshare {
        eprintln!("skipped: needs root and util-linux unshare to mount a read-only /dev/shm in a private namespace");
        return;
    }
    let dir = Scratch::new("shm");
    let script = format!(
        "mount -t tmpfs -o ro tmpfs /dev/shm && exec {} --instance {} --run-dir {}",
        bin("fuzzyloop-controller").display(),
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
    let dir = Scratch::new("stale");
    let inst = instance("stale");
    let victim = Guarded::spawn(
        Command::new(bin("fuzzyloop-controller"))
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
    let out = run(
        Command::new(bin("fuzzyloop"))
            .args([
                "run",
                "--quiet",
                "--no-plots",
                "--duration",
                "1s",
                "--instance",
                &inst,
                "--out",
            ])
            .arg(dir.path()),
        T,
    );
    assert!(
        out.status.success(),
        "{}\n{}",
        String::from_utf8_lossy(&out.stdout),
        stderr(&out)
    );
    assert_eq!(services_of(&inst), Vec::<String>::new());
}
