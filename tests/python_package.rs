//! clients/python as its users install it: a fresh venv (`python3 -m venv`), `pip install` of
//! the package (iceoryx2 and numpy from PyPI, pandas as its extra), then from outside the
//! repository the shipped examples `print_live.py` and `record_csv.py` against a real loop and
//! `fuzzyloop_client.read_run` on its run directory — pandas and numpy — every value equal to
//! the log as `fuzzyloop_engine` reads it, with the table's units; `read_run.py` gives the
//! report's tracking RMS.
//!
//! Needs python3 with `venv` (Debian: `apt-get install python3-venv`) and PyPI (or a pip
//! cache/index with iceoryx2 0.10.0, numpy, pandas, setuptools); .ci/run installs venv.

mod common;

use common::{bin, loop_run, run_dir_in, run_ok, skip, Guarded, Scratch};
use fuzzyloop_engine::log::schema::Access;
use fuzzyloop_engine::LogRow;
use std::path::{Path, PathBuf};
use std::process::Command;
use std::time::Duration;

fn client_dir() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("clients/python")
}

/// Copy a directory tree (no `__pycache__`, no build output), as a user's checkout has it.
fn copy_tree(from: &Path, to: &Path) {
    std::fs::create_dir_all(to).unwrap();
    for e in std::fs::read_dir(from).unwrap().flatten() {
        let name = e.file_name();
        let n = name.to_string_lossy();
        if n == "__pycache__" || n == "build" || n.ends_with(".egg-info") {
            continue;
        }
        let p = e.path();
        if p.is_dir() {
            copy_tree(&p, &to.join(&name));
        } else {
            std::fs::copy(&p, to.join(&name)).unwrap();
        }
    }
}

/// Python that writes `read_run(dir, pandas=…)` as JSON to a file: kind, units and every column's
/// values (null where the field is empty).
const DUMP: &str = r#"
import json, math, sys
import numpy as np
import fuzzyloop_client as fl
mode = sys.argv[2]
log = fl.read_run(sys.argv[1], pandas=(mode == "pandas"))
if mode == "pandas":
    names, units = list(log.columns), log.attrs["units"]
    cols = {n: [None if v is None or v is getattr(__import__("pandas"), "NA") or (isinstance(v, float) and math.isnan(v)) else v for v in log[n].astype(object).tolist()] for n in names}
else:
    names, units = list(log.keys()), log.units
    def values(a):
        if isinstance(a, np.ma.MaskedArray):
            return [None if m else int(v) for v, m in zip(a.data.tolist(), np.ma.getmaskarray(a).tolist())]
        return [None if isinstance(v, float) and math.isnan(v) else v for v in a.tolist()]
    cols = {n: values(log[n]) for n in names}
open(sys.argv[3], "w").write(json.dumps({"kind": type(log).__name__, "module": fl.__file__, "names": names, "units": units, "columns": cols}))
"#;

#[test]
fn the_python_package_installs_into_a_fresh_venv_and_reads_a_run() {
    let scratch = Scratch::new("pypkg");
    let venv = scratch.path().join("venv");
    let made = Command::new("python3")
        .args(["-m", "venv"])
        .arg(&venv)
        .output();
    match made {
        Ok(o) if o.status.success() => {}
        Ok(o) => {
            return skip(&format!(
                "python3 -m venv (Debian: apt-get install python3-venv): {}",
                common::stderr(&o).trim()
            ))
        }
        Err(e) => return skip(&format!("python3 ({e})")),
    }
    let py = venv.join("bin/python");
    // What a user's checkout has: the package directory, installed as the README says.
    let pkg = scratch.path().join("clients/python");
    copy_tree(&client_dir(), &pkg);
    let mut pip = Command::new(&py);
    pip.args(["-m", "pip", "install", "--quiet"])
        .arg(format!("{}[pandas]", pkg.display()));
    let installed = common::run(&mut pip, Duration::from_secs(900));
    if !installed.status.success() {
        return skip(&format!(
            "PyPI (pip install of iceoryx2==0.10.0, numpy, pandas, setuptools into a venv): {}",
            common::stderr(&installed).trim()
        ));
    }
    // The installed package, its pinned dependency, and the one iceoryx2 release it allows.
    let meta = run_ok(
        Command::new(&py)
            .current_dir(scratch.path())
            .arg("-c")
            .arg("import importlib.metadata as m, fuzzyloop_client as fl; print(fl.__file__); print(m.version('iceoryx2')); print(m.requires('fuzzyloop-client'))"),
        Duration::from_secs(60),
    );
    let meta = String::from_utf8_lossy(&meta.stdout).into_owned();
    let mut lines = meta.lines();
    let module = lines.next().unwrap_or_default();
    assert!(
        module.starts_with(venv.to_str().unwrap()) && module.contains("site-packages"),
        "fuzzyloop_client is not the venv's installed package: {module}"
    );
    assert_eq!(lines.next(), Some("0.10.0"), "iceoryx2 version: {meta}");
    assert!(meta.contains("'iceoryx2==0.10.0'"), "requirements: {meta}");

    // The shipped examples, copied away from the package directory: they import the
    // installed package (their fallback to ../ finds nothing there).
    let examples = scratch.path().join("examples");
    copy_tree(&client_dir().join("examples"), &examples);
    let root = scratch.path().join("ipc");
    let out = scratch.path().join("runs");
    let rec = scratch.path().join("rec.csv");
    let inst = common::instance("pypkg");
    let example = |name: &str, args: &[&str]| {
        let mut c = Command::new(&py);
        c.arg(examples.join(name))
            .args(["--instance", &inst, "--dof", "1"])
            .args(args)
            .current_dir(scratch.path())
            .env("FUZZYLOOP_IPC_ROOT", &root);
        c
    };
    let mut record = example("record_csv.py", &["--open-timeout", "60", "--out"]);
    record.arg(&rec);
    let record = Guarded::spawn(&mut record);
    let live = Guarded::spawn(&mut example("print_live.py", &[]));
    let mut run = loop_run(&bin("fuzzyloop"), &inst, "3s", &out);
    run.env("FUZZYLOOP_IPC_ROOT", &root);
    let run_out = Guarded::spawn(&mut run).wait(Duration::from_secs(120));
    assert!(
        run_out.status.success(),
        "fuzzyloop run failed:\n{}",
        common::stderr(&run_out)
    );
    let record = record.wait(Duration::from_secs(60));
    assert!(
        record.status.success(),
        "record_csv.py:\n{}",
        common::stderr(&record)
    );
    // print_live.py stops after the run's last period too; it printed while the loop ran.
    let live = live.wait(Duration::from_secs(30));
    let printed = String::from_utf8_lossy(&live.stdout).into_owned();
    let periods = printed
        .lines()
        .filter(|l| {
            l.split_whitespace()
                .next()
                .is_some_and(|k| k.parse::<u64>().is_ok())
        })
        .count();
    assert!(
        live.status.success() && periods >= 5,
        "print_live.py printed:\n{printed}\n{}",
        common::stderr(&live)
    );

    let dir = run_dir_in(&out);
    let log = fuzzyloop_engine::read_run_log::<1>(&dir).expect("run log");
    let recorded = std::fs::read_to_string(&rec).expect("record_csv.py output");
    assert!(
        recorded.lines().count() > 1000,
        "record_csv.py recorded {} lines of a 3 s run",
        recorded.lines().count()
    );

    // read_run, as a DataFrame and as numpy arrays: every field is the log's, with its unit.
    for mode in ["pandas", "numpy"] {
        // To a file: the values are more than a pipe holds while the test waits.
        let dump = scratch.path().join(format!("{mode}.json"));
        run_ok(
            Command::new(&py)
                .current_dir(scratch.path())
                .args(["-c", DUMP])
                .arg(&dir)
                .arg(mode)
                .arg(&dump),
            Duration::from_secs(120),
        );
        let got = common::read_json(&dump);
        assert_eq!(
            got["kind"],
            if mode == "pandas" {
                "DataFrame"
            } else {
                "RunLog"
            }
        );
        let header = fuzzyloop_engine::log_header_with::<1>(true, false);
        let names: Vec<&str> = header.split(',').collect();
        assert_eq!(got["names"], serde_json::json!(names), "{mode}: columns");
        let mut checked = 0;
        for c in LogRow::<1>::columns(true, false) {
            assert_eq!(got["units"][c.name], c.unit, "{mode}: unit of {}", c.name);
            let values = got["columns"][c.name]
                .as_array()
                .unwrap_or_else(|| panic!("{mode}: no column {}", c.name));
            assert_eq!(values.len(), log.len(), "{mode}: rows of {}", c.name);
            for (r, v) in log.iter().zip(values) {
                let want: Option<serde_json::Value> = match c.access {
                    Access::Joints { get, .. } => get(r).map(|x| x[0].into()),
                    Access::Float { get, .. } => get(r).map(Into::into),
                    Access::Count { get, .. } => get(r).map(Into::into),
                    Access::Flags { get, .. } => get(r).map(Into::into),
                };
                let same = match (&want, v) {
                    (None, serde_json::Value::Null) => true,
                    // Floats bit for bit (both sides read the shortest round-trip text).
                    (Some(w), v) if w.is_f64() => {
                        w.as_f64().map(f64::to_bits) == v.as_f64().map(f64::to_bits)
                    }
                    (Some(w), v) => w == v,
                    _ => false,
                };
                assert!(
                    same,
                    "{mode}: {} at k = {}: read_run {v}, log {want:?}",
                    c.name, r.k
                );
                checked += 1;
            }
        }
        println!("read_run ({mode}): {checked} values equal to the log");
    }

    // read_run.py: the report's tracking RMS, in rad.
    let report = common::read_json(&dir.join("report.json"));
    let want = report["tracking"]["rms_error_after_2s"]
        .as_f64()
        .expect("report tracking RMS");
    let o = run_ok(
        Command::new(&py)
            .current_dir(scratch.path())
            .arg(examples.join("read_run.py"))
            .arg(&dir),
        Duration::from_secs(120),
    );
    let got: serde_json::Value = serde_json::from_slice(&o.stdout).expect("read_run.py JSON");
    let rms = got["rms_error_after_2s"].as_f64().expect("RMS");
    assert!(
        (rms - want).abs() <= 1e-12 * want,
        "read_run.py RMS {rms}, report {want}"
    );
    assert_eq!(got["unit"], "rad");
    assert_eq!(got["rows"], log.len());
    println!("read_run.py: RMS after 2 s {rms:.6e} rad (report: {want:.6e})");
}
