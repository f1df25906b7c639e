//! Output folders of `sim` and `bench`: never mix a new result with stale files of an earlier
//! one. A folder that does not exist or is empty is used as is; a non-empty one is refused
//! (exit 2, it is the command line's `--out`) unless the user says what to do with it:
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
}
