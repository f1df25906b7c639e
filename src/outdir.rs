//! Output folders of `sim`, `bench` and `run`: never mix a new result with stale files of an
//! earlier one. Without `--out` every invocation gets its own new folder under the default
//! parent (`sim-out/20261217T041500Z-both/`, `bench-out/20261217T041500Z-jitter/`), and
//! `<parent>/latest` links to the newest. An explicit `--out` that does not exist or is empty
//! is used as is; a non-empty one is refused (exit 2) unless the user says what to do with it:
//! `sim --clean` removes the files `sim` writes (its own names, nothing else) first;
//! `bench … --append` adds the bench's files, whose names carry a time stamp, beside what is
//! there (how docs/results is updated on purpose).

use anyhow::{Context, Result};
use fuzzyloop_services::common::ExitStatusError;
use std::path::{Path, PathBuf};

/// What to do with a non-empty output folder.
pub enum NonEmpty<'a> {
    /// Refuse (the default of every command); the message names the option that allows it.
    Refuse { option: &'a str },
    /// Remove the entries for which `owned` is true (the command's own file names), keep the
    /// rest.
    Clean { owned: &'a dyn Fn(&str) -> bool },
    /// Keep everything and add (file names are unique by time stamp).
    Append,
}

/// Create `dir` if needed and apply `policy` to what is in it; returns the files removed.
pub fn prepare(dir: &Path, command: &str, policy: NonEmpty) -> Result<Vec<PathBuf>> {
    std::fs::create_dir_all(dir)
        .with_context(|| format!("cannot create output directory {}", dir.display()))?;
    let mut entries: Vec<PathBuf> = std::fs::read_dir(dir)
        .with_context(|| format!("cannot list {}", dir.display()))?
        .map(|e| e.map(|e| e.path()))
        .collect::<std::io::Result<_>>()
        .with_context(|| format!("cannot list {}", dir.display()))?;
    entries.sort();
    if entries.is_empty() {
        return Ok(Vec::new());
    }
    match policy {
        NonEmpty::Append => Ok(Vec::new()),
        NonEmpty::Refuse { option } => {
            let shown: Vec<String> = entries
                .iter()
                .take(3)
                .filter_map(|p| p.file_name().map(|n| n.to_string_lossy().into_owned()))
                .collect();
            Err(ExitStatusError {
                code: 2,
                message: format!(
                    "{command}: --out {} is not empty ({} entries: {}{}); use an empty or new folder, or {option}",
                    dir.display(),
                    entries.len(),
                    shown.join(", "),
                    if entries.len() > 3 { ", ..." } else { "" },
                ),
            }
            .into())
        }
        NonEmpty::Clean { owned } => {
            let mut removed = Vec::new();
            for p in entries {
                let mine = p.is_file() && p.file_name().and_then(|n| n.to_str()).is_some_and(owned);
                if mine {
                    std::fs::remove_file(&p)
                        .with_context(|| format!("cannot remove {}", p.display()))?;
                    removed.push(p);
                }
            }
            Ok(removed)
        }
    }
}

/// A readable UTC time stamp to the second, e.g. `20261217T041500Z` (RFC 3339 by humantime,
/// without the separators, so that it sorts and is a safe file name).
pub fn utc_stamp(t: std::time::SystemTime) -> String {
    humantime::format_rfc3339_seconds(t)
        .to_string()
        .replace(['-', ':'], "")
}

/// A new folder `parent/<name>` for one invocation (`name` carries a time stamp; should it be
/// taken, by a second invocation in the same second, `<name>-2`, `<name>-3`, ...), created
/// atomically, and `parent/latest` pointed at it. Returns the new folder.
pub fn new_in(parent: &Path, name: &str) -> Result<PathBuf> {
    std::fs::create_dir_all(parent)
        .with_context(|| format!("cannot create output directory {}", parent.display()))?;
    for i in 1..1000 {
        let leaf = if i == 1 {
            name.to_string()
        } else {
            format!("{name}-{i}")
        };
        let dir = parent.join(&leaf);
        match std::fs::create_dir(&dir) {
            Ok(()) => {
                if let Err(e) = link_latest(parent, &leaf) {
                    eprintln!(
                        "warning: could not point {} at {leaf}: {e:#}",
                        parent.join(LATEST).display()
                    );
                }
                return Ok(dir);
            }
            Err(e) if e.kind() == std::io::ErrorKind::AlreadyExists => continue,
            Err(e) => {
                return Err(e).with_context(|| format!("cannot create {}", dir.display()));
            }
        }
    }
    anyhow::bail!(
        "cannot create a new folder {name}-N in {}: 999 exist",
        parent.display()
    )
}

/// The name of the link to the newest folder of an output parent.
pub const LATEST: &str = "latest";

/// Point `parent/latest` at `leaf` (relative, so the tree can be moved), replacing an older
/// link atomically (a new link renamed over it). A real file or folder named `latest` is left
/// alone (an error).
fn link_latest(parent: &Path, leaf: &str) -> Result<()> {
    let link = parent.join(LATEST);
    if let Ok(m) = std::fs::symlink_metadata(&link) {
        if !m.file_type().is_symlink() {
            anyhow::bail!("it exists and is not a symbolic link");
        }
    }
    let tmp = parent.join(format!(".{LATEST}.{}", std::process::id()));
    let _ = std::fs::remove_file(&tmp);
    std::os::unix::fs::symlink(leaf, &tmp)
        .with_context(|| format!("cannot create {}", tmp.display()))?;
    std::fs::rename(&tmp, &link).with_context(|| format!("cannot replace {}", link.display()))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn refuse_names_the_folder_clean_removes_only_owned_files() {
        let dir = std::env::temp_dir().join(format!("fuzzyloop-outdir-{}", std::process::id()));
        let _ = std::fs::remove_dir_all(&dir);
        assert!(prepare(&dir, "sim", NonEmpty::Refuse { option: "--clean" })
            .unwrap()
            .is_empty());
        std::fs::write(dir.join("robust.csv"), "old").unwrap();
        std::fs::write(dir.join("notes.txt"), "mine").unwrap();
        let e = prepare(&dir, "sim", NonEmpty::Refuse { option: "--clean" }).unwrap_err();
        let s = e.downcast_ref::<ExitStatusError>().unwrap();
        assert_eq!(s.code, 2);
        assert!(
            s.message.contains("not empty") && s.message.contains("--clean"),
            "{}",
            s.message
        );
        let owned = |n: &str| n.ends_with(".csv");
        let removed = prepare(&dir, "sim", NonEmpty::Clean { owned: &owned }).unwrap();
        assert_eq!(removed, [dir.join("robust.csv")]);
        assert!(dir.join("notes.txt").exists());
        assert!(prepare(&dir, "bench", NonEmpty::Append).unwrap().is_empty());
        let _ = std::fs::remove_dir_all(&dir);
    }
    #[test]
    fn new_in_makes_a_new_stamped_folder_each_time_and_links_latest() {
        let parent = std::env::temp_dir().join(format!("fuzzyloop-newin-{}", std::process::id()));
        let _ = std::fs::remove_dir_all(&parent);
        let stamp =
            utc_stamp(std::time::UNIX_EPOCH + std::time::Duration::from_secs(1_797_480_900));
        assert_eq!(stamp, "20261217T041500Z");
        let a = new_in(&parent, &format!("{stamp}-both")).unwrap();
        let b = new_in(&parent, &format!("{stamp}-both")).unwrap();
        assert_eq!(a, parent.join("20261217T041500Z-both"));
        assert_eq!(b, parent.join("20261217T041500Z-both-2"));
        assert!(a.is_dir() && b.is_dir());
        let link = std::fs::read_link(parent.join(LATEST)).unwrap();
        assert_eq!(link, Path::new("20261217T041500Z-both-2"));
        // No temporary link is left behind.
        let names: Vec<_> = std::fs::read_dir(&parent)
            .unwrap()
            .flatten()
            .map(|e| e.file_name())
            .collect();
        assert_eq!(names.len(), 3, "{names:?}");
        let _ = std::fs::remove_dir_all(&parent);
    }
}
