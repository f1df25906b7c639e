//! Where an instance's iceoryx2 files live ([`Domain`]): its root directory, its /dev/shm
//! prefix, and the checks that keep one user's loops private to that user.

use crate::error::DomainError;
use iceoryx2::prelude::*;

/// Where an instance's iceoryx2 files live: a root directory (iceoryx2's registry of nodes
/// and services) and a file-name prefix for its shared memory in /dev/shm. Private to one user
/// by default, so that one user's loops can neither block nor be blocked by another's (a root
/// run used to leave iceoryx2's shared `/tmp/iceoryx2` readable by root only):
///
/// - `$FUZZYLOOP_IPC_ROOT` if set (the systemd units set `/run/fuzzyloop/ipc`, made by
///   `fuzzyloop-prepare.service` for the service user), else `/tmp/fuzzyloop-<uid>`, created
///   mode 0700;
/// - prefix `fl<uid>x<tag>_`: the root directory's owner and an FNV-1a tag of its path, so
///   that two domains never share a file in /dev/shm.
///
/// Who may read and write: the owner of the root directory (iceoryx2 creates its service files
/// owner-only) and root. What remains shared: iceoryx2's node counter segment
/// `/dev/shm/fl<uid>x<tag>_…global_mgmt` is created world-writable by iceoryx2 itself: a
/// damaged one of ours is replaced, one planted by another user is refused naming it
/// (docs/architecture.md "Who may read and write the shared memory").
#[derive(Debug, Clone)]
pub struct Domain {
    pub(crate) root: std::path::PathBuf,
    pub(crate) config: iceoryx2::config::Config,
}

/// Size of iceoryx2 0.10's node counter segment in /dev/shm (see [`Domain`]).
const NODE_COUNTER_LEN: u64 = 16;

/// Environment variable naming the iceoryx2 root directory of the instances ([`Domain`]).
pub const IPC_ROOT_ENV: &str = "FUZZYLOOP_IPC_ROOT";

/// The systemd units' domain (`fuzzyloop-prepare.service` makes it for the service user).
pub const UNITS_ROOT: &str = "/run/fuzzyloop/ipc";

/// The login name of `uid` from /etc/passwd, if it has one.
pub fn user_name(uid: u32) -> Option<String> {
    let text = std::fs::read_to_string("/etc/passwd").ok()?;
    text.lines().find_map(|l| {
        let mut f = l.split(':');
        let name = f.next()?;
        let id = f.nth(1)?;
        (id == uid.to_string()).then(|| name.to_string())
    })
}

pub(crate) fn euid() -> u32 {
    rustix::process::geteuid().as_raw()
}

impl Domain {
    /// This process's domain: `$FUZZYLOOP_IPC_ROOT`, else `/tmp/fuzzyloop-<uid>`; the directory
    /// is created (0700) when missing and must belong to this user (or this user be root).
    pub fn from_env() -> Result<Self, DomainError> {
        let root = match std::env::var_os(IPC_ROOT_ENV).filter(|v| !v.is_empty()) {
            Some(r) => std::path::PathBuf::from(r),
            None => std::path::PathBuf::from(format!("/tmp/fuzzyloop-{}", euid())),
        };
        Self::prepare(&root)?;
        Self::at(&root)
    }

    pub(crate) fn prepare(root: &std::path::Path) -> Result<(), DomainError> {
        use std::os::unix::fs::{DirBuilderExt, MetadataExt, PermissionsExt};
        let perm = |reason: String| DomainError {
            path: root.display().to_string(),
            reason,
        };
        match std::fs::DirBuilder::new()
            .recursive(true)
            .mode(0o700)
            .create(root)
        {
            Ok(()) => {}
            Err(e) => return Err(perm(format!("cannot create it: {e}"))),
        }
        // Not through a symlink, and only this user's own directory — root included: a
        // directory another user made (say /tmp/fuzzyloop-0 before root's first run) is theirs
        // to fill with registry files and planted links.
        let meta =
            std::fs::symlink_metadata(root).map_err(|e| perm(format!("cannot read it: {e}")))?;
        if !meta.is_dir() {
            return Err(perm(
                "it is not a directory (a symlink is refused too)".into(),
            ));
        }
        let me = euid();
        if meta.uid() != me {
            return Err(perm(format!(
                "it belongs to uid {}, this process runs as uid {me}; remove it, run as its owner, or set {IPC_ROOT_ENV} to a directory of your own",
                meta.uid()
            )));
        }
        if meta.permissions().mode() & 0o002 != 0 {
            return Err(perm(
                "it is writable by every user, so anyone could replace the loop's registry; chmod o-w it"
                    .into(),
            ));
        }
        Ok(())
    }

    /// The domain rooted at the existing directory `root` (prefix from its owner).
    pub fn at(root: &std::path::Path) -> Result<Self, DomainError> {
        use std::os::unix::fs::MetadataExt;
        let err = |reason: String| DomainError {
            path: root.display().to_string(),
            reason,
        };
        let meta = std::fs::metadata(root).map_err(|e| err(format!("cannot read it: {e}")))?;
        let mut config = iceoryx2::config::Config::default();
        let mut dir = root.display().to_string();
        if !dir.ends_with('/') {
            dir.push('/');
        }
        let path = iceoryx2::prelude::Path::new(dir.as_bytes())
            .map_err(|e| err(format!("not usable as iceoryx2's root path: {e:?}")))?;
        config.global.set_root_path(&path);
        // Per user and per root: two domains never share a file in /dev/shm (FNV-1a of the
        // root path; a stable, dependency-free 32-bit tag is enough to keep them apart).
        let tag = root
            .as_os_str()
            .as_encoded_bytes()
            .iter()
            .fold(0x811c_9dc5u32, |h, &b| {
                (h ^ b as u32).wrapping_mul(0x0100_0193)
            });
        let prefix = format!("fl{}x{tag:08x}_", meta.uid());
        config.global.prefix = FileName::new(prefix.as_bytes())
            .map_err(|e| err(format!("prefix {prefix:?}: {e:?}")))?;
        Ok(Self {
            root: root.to_path_buf(),
            config,
        })
    }

    /// The root directory.
    pub fn root(&self) -> &std::path::Path {
        &self.root
    }

    /// The uid owning the root directory (whose loops this domain holds).
    pub fn owner_uid(&self) -> Option<u32> {
        use std::os::unix::fs::MetadataExt;
        std::fs::symlink_metadata(&self.root).ok().map(|m| m.uid())
    }

    /// "domain /tmp/fuzzyloop-1000 (owner alice, uid 1000)": whose loops a line shows.
    pub fn describe(&self) -> String {
        match self.owner_uid() {
            Some(uid) => format!(
                "domain {} (owner {}, uid {uid})",
                self.root.display(),
                user_name(uid).unwrap_or_else(|| "?".into())
            ),
            None => format!("domain {} (owner unknown)", self.root.display()),
        }
    }

    /// The domains a monitor (`status`, `status --list`) looks into: the one named
    /// (`explicit`), else this user's own ([`Domain::from_env`]) and the units'
    /// `/run/fuzzyloop/ipc`. No other user's domain unless named: root's `status` showed
    /// another user's loop as the default instance (issue 24, item 3). A directory
    /// `/tmp/fuzzyloop-<uid>` not owned by that uid is ignored unless named (then shown, with
    /// a warning); returns the warnings too.
    pub fn visible(explicit: Option<&std::path::Path>) -> (Vec<Self>, Vec<String>) {
        let mut out: Vec<Self> = Vec::new();
        let mut warnings = Vec::new();
        // `named`: the caller named this root (--ipc-root), so a misnamed one is shown, with
        // the warning; found by default, it is ignored.
        let mut add = |r: Result<Self, DomainError>, named: bool, warnings: &mut Vec<String>| {
            match r {
                Ok(d) => {
                    let misnamed = d.misnamed();
                    let trusted = misnamed.is_none() || named;
                    if let Some(w) = misnamed {
                        warnings.push(if named {
                            format!("{}: {w}; shown because you named it", d.root.display())
                        } else {
                            format!(
                                "ignoring {}: {w}; name it with --ipc-root only if you trust that user",
                                d.root.display()
                            )
                        });
                    }
                    if trusted && !out.iter().any(|o| o.root == d.root) {
                        out.push(d);
                    }
                }
                Err(e) => warnings.push(format!("{e}")),
            }
        };
        match explicit {
            Some(root) => add(Self::at(root), true, &mut warnings),
            None => {
                add(Self::from_env(), false, &mut warnings);
                let units = std::path::Path::new(UNITS_ROOT);
                if units.is_dir() {
                    add(Self::at(units), false, &mut warnings);
                }
            }
        }
        (out, warnings)
    }

    /// Why this domain is not to be trusted as the user its name says: `/tmp/fuzzyloop-<uid>`
    /// owned by another uid (or with a non-canonical uid, such as `fuzzyloop-00`).
    fn misnamed(&self) -> Option<String> {
        let name = self.root.file_name()?.to_str()?;
        let uid = name.strip_prefix("fuzzyloop-")?;
        if self.root.parent() != Some(std::path::Path::new("/tmp")) {
            return None;
        }
        let owner = self.owner_uid()?;
        (uid != owner.to_string()).then(|| {
            format!(
                "its name says uid {uid}, but it belongs to uid {owner} ({})",
                user_name(owner).unwrap_or_else(|| "?".into())
            )
        })
    }

    /// The shared-memory file-name prefix of this domain.
    pub fn prefix(&self) -> String {
        self.config.global.prefix.to_string()
    }

    /// iceoryx2's node counter of this domain (`/dev/shm/<prefix>…global_mgmt`), which
    /// iceoryx2 creates world-writable: remove it if it is ours, so that the next node creates
    /// a fresh one (a node id is unique by pid and creation time as well, so a counter
    /// restarting from 0 cannot collide); refuse, naming it, if another user planted it.
    /// Returns how many were removed.
    pub(crate) fn repair_node_counter(&self, only_damaged: bool) -> Result<usize, DomainError> {
        use std::os::unix::fs::MetadataExt;
        let prefix = self.prefix();
        let mut removed = 0;
        let Ok(dir) = std::fs::read_dir("/dev/shm") else {
            return Ok(0);
        };
        for e in dir.flatten() {
            let name = e.file_name().to_string_lossy().into_owned();
            if !(name.starts_with(&prefix) && name.ends_with(".global_mgmt")) {
                continue;
            }
            let path = e.path();
            let Ok(meta) = std::fs::symlink_metadata(&path) else {
                continue;
            };
            if meta.uid() != euid() {
                return Err(DomainError {
                    path: path.display().to_string(),
                    reason: format!(
                        "iceoryx2's node counter of this domain belongs to uid {} (another user created it to block this user's loops); remove it as root",
                        meta.uid()
                    ),
                });
            }
            // iceoryx2 0.10 creates it with 16 bytes; a shorter one cannot be mapped, and
            // opening it would wait out iceoryx2's creation timeouts (~10 s) before failing.
            if (!only_damaged || meta.len() < NODE_COUNTER_LEN)
                && std::fs::remove_file(&path).is_ok()
            {
                removed += 1;
            }
        }
        Ok(removed)
    }

    /// The iceoryx2 configuration of this domain (root path and prefix set).
    pub fn iceoryx2_config(&self) -> &iceoryx2::config::Config {
        &self.config
    }
}
