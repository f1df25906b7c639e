//! The libraries C programs link export what the header declares: every `fuzzyloop_peer_*`
//! function of fuzzyloop_peer.h is a defined global symbol of the static and the shared
//! library, and they export no other `fuzzyloop_peer_*` function. (Having an integration test
//! also makes `cargo test --workspace` build both libraries, where tests/external.rs links the
//! C example against the static one.)

use std::collections::BTreeSet;
use std::path::{Path, PathBuf};
use std::process::Command;

/// Where `cargo test` puts this package's libraries: target/<profile>/deps, beside this test
/// (a dependency's libraries stay there; only `cargo build -p fuzzyloop-client-c` copies them
/// up to target/<profile>, as clients/c/README.md says).
fn deps_dir() -> PathBuf {
    let exe = std::env::current_exe().expect("current_exe");
    exe.parent()
        .expect("the test runs from target/<profile>/deps")
        .to_path_buf()
}

/// The functions the header declares: `fuzzyloop_peer_NAME(` not inside a comment line.
fn declared() -> BTreeSet<String> {
    let h = Path::new(env!("CARGO_MANIFEST_DIR")).join("fuzzyloop_peer.h");
    let text = std::fs::read_to_string(&h).unwrap_or_else(|e| panic!("{}: {e}", h.display()));
    let mut out = BTreeSet::new();
    for line in text.lines() {
        let t = line.trim_start();
        if t.starts_with('*') || t.starts_with("/*") || t.starts_with("//") || t.starts_with('#') {
            continue;
        }
        let mut rest = t;
        while let Some(i) = rest.find("fuzzyloop_peer_") {
            let tail = &rest[i..];
            let end = tail
                .find(|c: char| !(c.is_ascii_alphanumeric() || c == '_'))
                .unwrap_or(tail.len());
            if tail[end..].trim_start().starts_with('(') {
                out.insert(tail[..end].to_string());
            }
            rest = &tail[end..];
        }
    }
    out
}

/// Defined global `fuzzyloop_peer_*` function symbols of `lib`, by binutils' nm.
fn exported(lib: &Path, dynamic: bool) -> BTreeSet<String> {
    assert!(
        lib.is_file(),
        "{} missing: `cargo test` builds it with this test (the package's crate types)",
        lib.display()
    );
    let mut nm = Command::new("nm");
    nm.args(["--defined-only", "--extern-only"]);
    if dynamic {
        nm.arg("--dynamic");
    }
    let o = nm
        .arg(lib)
        .output()
        .unwrap_or_else(|e| panic!("nm (binutils) is needed to read {}: {e}", lib.display()));
    assert!(
        o.status.success(),
        "nm {}: {}",
        lib.display(),
        String::from_utf8_lossy(&o.stderr)
    );
    String::from_utf8_lossy(&o.stdout)
        .lines()
        .filter_map(|l| {
            let mut f = l.split_whitespace().rev();
            let name = f.next()?;
            let kind = f.next()?;
            (kind == "T" && name.starts_with("fuzzyloop_peer_")).then(|| name.to_string())
        })
        .collect()
}

#[test]
fn the_header_lists_functions() {
    let d = declared();
    assert!(
        d.contains("fuzzyloop_peer_run_controller") && d.len() >= 5,
        "the header parse found only {d:?}"
    );
}

#[test]
fn the_static_library_exports_exactly_the_header_functions() {
    let lib = deps_dir().join("libfuzzyloop_client_c.a");
    assert_eq!(exported(&lib, false), declared(), "{}", lib.display());
}

#[test]
fn the_shared_library_exports_exactly_the_header_functions() {
    let lib = deps_dir().join("libfuzzyloop_client_c.so");
    assert_eq!(exported(&lib, true), declared(), "{}", lib.display());
}
