//! The iceoryx2 side of a fuzzyloop instance. Services are named under the instance name
//! (`fuzzyloop/<instance>/state`, `…/command`, `…/status` plus the wake-up events), so two
//! loops can run side by side. Publishers never block: a slow subscriber loses its oldest
//! samples (safe overflow), and the logger counts them by sequence gaps.
//!
//! ```no_run
//! use fuzzyloop_ipc::{Instance, Role};
//! let inst = Instance::new("demo").unwrap();
//! let node = inst.node(Role::Controller).unwrap();
//! let ports = inst.controller_ports::<1>(&node, 1024).unwrap();
//! ```

pub use fuzzyloop_samples::SenderId;
pub use fuzzyloop_samples::{CoarseHistogram, LoopStatus};
use fuzzyloop_samples::{CommandSample, StateSample, SAMPLE_VERSION};
pub use iceoryx2::node::Node as Iox2Node;
use iceoryx2::node::NodeView;
use iceoryx2::port::listener::Listener;
use iceoryx2::port::notifier::Notifier;
use iceoryx2::port::publisher::Publisher;
use iceoryx2::port::subscriber::Subscriber;
use iceoryx2::prelude::*;
use iceoryx2::service::attribute::{AttributeSpecifier, AttributeVerifier};
use iceoryx2::service::port_factory::publish_subscribe::PortFactory as PubSubFactory;
use iceoryx2::service::static_config::StaticConfig;
use std::fmt::Debug;

/// The iceoryx2 service flavour: inter-process, shared memory in /dev/shm.
pub type Svc = ipc::Service;

/// This build: crate version + git commit (+ `-dirty`), or the version alone without git
/// (build.rs). Every pub-sub service of an instance carries it as `fuzzyloop.build`; processes
/// of another build refuse to open them ([`IpcError::BuildMismatch`]).
pub const BUILD_ID: &str = env!("FUZZYLOOP_BUILD_ID");

/// The shortest timeout an event wait may be given: iceoryx2 0.10 waits with `SO_RCVTIMEO`
/// in whole µs, and a timeout under 1 µs becomes `{0 s, 0 µs}`, which the kernel reads as "no
/// timeout": the wait then blocks until the next event. A plant that woke within 1 µs of its
/// deadline blocked there until a command came, and a controller restarted meanwhile waited
/// for a state that never came: the loop hung (issue 25, item 5).
pub const MIN_EVENT_WAIT: core::time::Duration = core::time::Duration::from_micros(1);

/// `timeout` raised to [`MIN_EVENT_WAIT`], for every event wait.
#[inline]
pub fn event_wait_timeout(timeout: core::time::Duration) -> core::time::Duration {
    timeout.max(MIN_EVENT_WAIT)
}

/// Environment variable that overrides [`BUILD_ID`] at run time (a test and operations knob:
/// e.g. to show the refusal between builds without building twice). Empty = not set; at most
/// 128 bytes are used.
pub const BUILD_ID_ENV: &str = "FUZZYLOOP_BUILD_ID";

/// The build id this process declares and requires: `$FUZZYLOOP_BUILD_ID` if set, else
/// [`BUILD_ID`].
pub fn build_id() -> &'static str {
    static ID: std::sync::OnceLock<String> = std::sync::OnceLock::new();
    ID.get_or_init(|| {
        std::env::var(BUILD_ID_ENV)
            .ok()
            .map(|v| {
                let v = v.trim();
                let mut end = v.len().min(128);
                while !v.is_char_boundary(end) {
                    end -= 1;
                }
                v[..end].to_string()
            })
            .filter(|v| !v.is_empty())
            .unwrap_or_else(|| BUILD_ID.to_string())
    })
}

/// QoS of every publish-subscribe service of an instance (state, command, status): creators
/// and openers use these values, and a third-party client must request no more than them
/// (iceoryx2 refuses an open that asks for more) — docs/interop.md "QoS".
pub mod qos {
    /// Publishers per stream: exactly one (the trust boundary, docs/architecture.md).
    pub const MAX_PUBLISHERS: usize = 1;
    /// Subscribers per stream: controller/plant, logger, monitors and clients share them.
    pub const MAX_SUBSCRIBERS: usize = 8;
    /// Nodes that may open one service.
    pub const MAX_NODES: usize = 16;
    /// Samples a subscriber may hold at once.
    pub const MAX_BORROWED_SAMPLES: usize = 2;
    /// No history: a late subscriber gets only samples published after it joined.
    pub const HISTORY_SIZE: usize = 0;
    /// A full subscriber buffer drops its oldest sample; the publisher never blocks.
    pub const SAFE_OVERFLOW: bool = true;
    /// The state and command services' subscriber buffer bound is `ipc.logger_buffer`, at
    /// least this.
    pub const MIN_STREAM_BUFFER: usize = 16;
    /// Buffer of the plant's and the controller's own subscribers.
    pub const PEER_BUFFER: usize = 8;
    /// Subscriber buffer bound (and monitor buffer) of the status service.
    pub const STATUS_BUFFER: usize = 4;
    /// Event services (`state-event`, `command-event`): listeners.
    pub const EVENT_MAX_LISTENERS: usize = 8;
    /// Event services: notifiers. One: the state event's is the plant's, the command event's
    /// the controller's; a foreign notifier cannot join to wake the plant in a loop (issue 24,
    /// item 1). A restarted peer gets the slot back when its dead predecessor's node is cleaned
    /// up (`Instance::node` does that before it opens the services).
    pub const EVENT_MAX_NOTIFIERS: usize = 1;
    /// Event services: nodes.
    pub const EVENT_MAX_NODES: usize = 16;

    /// The subscriber buffer bound of the state and command services for `ipc.logger_buffer`.
    pub const fn stream_buffer(logger_buffer: usize) -> usize {
        if logger_buffer > MIN_STREAM_BUFFER {
            logger_buffer
        } else {
            MIN_STREAM_BUFFER
        }
    }
}

/// Service-name suffixes of an instance (`fuzzyloop/<instance>/<suffix>`).
pub mod service {
    /// StateSample<N>, plant → controller, logger, clients.
    pub const STATE: &str = "state";
    /// CommandSample<N>, controller → plant, logger, clients.
    pub const COMMAND: &str = "command";
    /// LoopStatus, plant → monitors, a few times a second.
    pub const STATUS: &str = "status";
    /// Event: the plant published a state.
    pub const STATE_EVENT: &str = "state-event";
    /// Event: the controller published a command.
    pub const COMMAND_EVENT: &str = "command-event";
    /// Attribute keys every pub-sub service declares: n, sample version, build.
    pub const ATTR_DOF: &str = "fuzzyloop.dof";
    /// See [`ATTR_DOF`].
    pub const ATTR_VERSION: &str = "fuzzyloop.version";
    /// See [`ATTR_DOF`].
    pub const ATTR_BUILD: &str = "fuzzyloop.build";
}

/// One service of the wire contract, as a client must open it.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct ServiceContract {
    /// Suffix ([`service`]).
    pub what: &'static str,
    /// The full iceoryx2 service name.
    pub name: String,
    /// "publish_subscribe" or "event".
    pub pattern: &'static str,
    /// iceoryx2 payload type name (pub-sub only).
    pub type_name: Option<&'static str>,
    /// Payload size and alignment [bytes] (pub-sub only).
    pub size: usize,
    /// See `size`.
    pub alignment: usize,
    /// `fuzzyloop.dof` attribute (pub-sub only; 0 for the status).
    pub dof: usize,
    /// Subscriber buffer bound (pub-sub only).
    pub subscriber_max_buffer_size: usize,
}

/// Everything a third-party client needs to reach an instance (`fuzzyloop interop`,
/// docs/interop.md): the domain's iceoryx2 config values and each service's name, type and
/// QoS. The facts live here; the CLI only prints them.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct Contract {
    /// Instance name.
    pub instance: String,
    /// iceoryx2 `global.root_path` (with a trailing slash, as iceoryx2 wants it).
    pub root_path: String,
    /// iceoryx2 `global.prefix`.
    pub prefix: String,
    /// Sample version (`fuzzyloop.version` attribute, part of the type names).
    pub sample_version: u32,
    /// Degrees of freedom of the streams.
    pub dof: usize,
    /// Build id the services declare (`fuzzyloop.build`; a client need not require it).
    pub build: String,
    /// The services.
    pub services: Vec<ServiceContract>,
}

/// Which process a node belongs to.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Role {
    /// The plant emulator (clock master).
    Plant,
    /// The controller.
    Controller,
    /// The logger.
    Logger,
    /// A read-only observer (`fuzzyloop run`'s progress, `fuzzyloop status`).
    Monitor,
}

impl Role {
    fn as_str(self) -> &'static str {
        match self {
            Self::Plant => "plant",
            Self::Controller => "controller",
            Self::Logger => "logger",
            Self::Monitor => "monitor",
        }
    }
}

/// What went wrong on the IPC side; each variant says what to do.
#[derive(Debug, thiserror::Error)]
pub enum IpcError {
    /// The instance name is not usable as part of a service name.
    #[error("invalid instance name {0:?}: use 1 to 64 characters of [A-Za-z0-9_-]")]
    InvalidInstance(String),
    /// Another live process already has this role in this instance.
    #[error("instance {instance:?} already has a running {role}{}; stop it first or pick another --instance", pid.map(|p| format!(" (pid {p})")).unwrap_or_default())]
    AlreadyRunning {
        /// Instance.
        instance: String,
        /// Role.
        role: &'static str,
        /// Its PID, when its node is registered.
        pid: Option<i32>,
    },
    /// iceoryx2 could not create the node (permissions of /dev/shm, …).
    #[error("cannot create iceoryx2 node {name}: {reason}; check that /dev/shm and the instance's iceoryx2 root {root} are writable by this user")]
    Node {
        /// Node name.
        name: String,
        /// The domain's root directory.
        root: String,
        /// iceoryx2's reason.
        reason: String,
    },
    /// The domain's root directory is unusable.
    #[error("iceoryx2 root directory {path}: {reason}")]
    Domain {
        /// The directory (or lock file).
        path: String,
        /// What is wrong and what to do.
        reason: String,
    },
    /// The peer was built for another n or sample version.
    #[error("service {service} belongs to a loop built for {theirs}, this process is built for n = {ours_dof}, sample version {SAMPLE_VERSION}: plant and controller must be built for the same number of degrees of freedom")]
    DimensionMismatch {
        /// Service name.
        service: String,
        /// What the other side declares.
        theirs: String,
        /// Our N.
        ours_dof: usize,
    },
    /// The running instance's services were created by another build of fuzzyloop.
    #[error("service {service} was created by fuzzyloop build {theirs}, this process is build {ours}: plant, controller and logger of one instance must be the same build; install one build for all three processes and restart the whole instance (systemctl restart fuzzyloop@{instance}.target, or stop it and start `fuzzyloop run` again)")]
    BuildMismatch {
        /// Instance.
        instance: String,
        /// Service name.
        service: String,
        /// The build the existing service declares.
        theirs: String,
        /// Our build id.
        ours: String,
    },
    /// Opening or creating a service or port failed otherwise.
    #[error("cannot set up {what} {service}: {reason}; if a previous run crashed, its leftovers are removed at start, otherwise check /dev/shm permissions and free space")]
    Service {
        /// What was being set up.
        what: &'static str,
        /// Service name.
        service: String,
        /// iceoryx2's reason.
        reason: String,
    },
    /// The stream already has its one publisher (another process of this role, or a foreign
    /// program).
    #[error("{service} already has its publisher (a fuzzyloop stream has exactly one): another process publishes on it; stop it or pick another --instance")]
    StreamTaken {
        /// Service name.
        service: String,
    },
    /// Sending failed.
    #[error("cannot send on {service}: {reason}")]
    Send {
        /// Service name.
        service: &'static str,
        /// iceoryx2's reason.
        reason: String,
    },
    /// Receiving failed.
    #[error("cannot receive on {service}: {reason}")]
    Receive {
        /// Service name.
        service: &'static str,
        /// iceoryx2's reason.
        reason: String,
    },
}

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
    root: std::path::PathBuf,
    config: iceoryx2::config::Config,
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

fn euid() -> u32 {
    // SAFETY: geteuid has no preconditions and cannot fail.
    unsafe { libc::geteuid() }
}

impl Domain {
    /// This process's domain: `$FUZZYLOOP_IPC_ROOT`, else `/tmp/fuzzyloop-<uid>`; the directory
    /// is created (0700) when missing and must belong to this user (or this user be root).
    pub fn from_env() -> Result<Self, IpcError> {
        let root = match std::env::var_os(IPC_ROOT_ENV).filter(|v| !v.is_empty()) {
            Some(r) => std::path::PathBuf::from(r),
            None => std::path::PathBuf::from(format!("/tmp/fuzzyloop-{}", euid())),
        };
        Self::prepare(&root)?;
        Self::at(&root)
    }

    fn prepare(root: &std::path::Path) -> Result<(), IpcError> {
        use std::os::unix::fs::{DirBuilderExt, MetadataExt, PermissionsExt};
        let perm = |reason: String| IpcError::Domain {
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
    pub fn at(root: &std::path::Path) -> Result<Self, IpcError> {
        use std::os::unix::fs::MetadataExt;
        let err = |reason: String| IpcError::Domain {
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

    /// Domains a monitor may look into for an instance: `$FUZZYLOOP_IPC_ROOT`, the units'
    /// `/run/fuzzyloop/ipc`, every `/tmp/fuzzyloop-<uid>` (only root can read the others').
    pub fn candidates() -> Vec<Self> {
        let mut roots: Vec<std::path::PathBuf> = Vec::new();
        if let Some(r) = std::env::var_os(IPC_ROOT_ENV).filter(|v| !v.is_empty()) {
            roots.push(r.into());
        }
        roots.push(format!("/tmp/fuzzyloop-{}", euid()).into());
        roots.push("/run/fuzzyloop/ipc".into());
        if let Ok(rd) = std::fs::read_dir("/tmp") {
            let mut more: Vec<_> = rd
                .flatten()
                .map(|e| e.path())
                .filter(|p| {
                    p.file_name()
                        .and_then(|n| n.to_str())
                        .and_then(|n| n.strip_prefix("fuzzyloop-"))
                        .is_some_and(|u| !u.is_empty() && u.bytes().all(|b| b.is_ascii_digit()))
                })
                .collect();
            more.sort();
            roots.extend(more);
        }
        let mut out: Vec<Self> = Vec::new();
        for r in roots {
            if r.is_dir() && !out.iter().any(|d| d.root == r) {
                if let Ok(d) = Self::at(&r) {
                    out.push(d);
                }
            }
        }
        out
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
    /// `/tmp/fuzzyloop-<uid>` not owned by that uid is ignored; returns the warnings too.
    pub fn visible(explicit: Option<&std::path::Path>) -> (Vec<Self>, Vec<String>) {
        let mut out: Vec<Self> = Vec::new();
        let mut warnings = Vec::new();
        let mut add = |r: Result<Self, IpcError>, warnings: &mut Vec<String>| match r {
            Ok(d) => {
                if let Some(w) = d.misnamed() {
                    warnings.push(w);
                } else if !out.iter().any(|o| o.root == d.root) {
                    out.push(d);
                }
            }
            Err(e) => warnings.push(format!("{e}")),
        };
        match explicit {
            Some(root) => add(Self::at(root), &mut warnings),
            None => {
                add(Self::from_env(), &mut warnings);
                let units = std::path::Path::new(UNITS_ROOT);
                if units.is_dir() {
                    add(Self::at(units), &mut warnings);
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
                "ignoring {}: its name says uid {uid}, but it belongs to uid {owner} ({}); name it with --ipc-root only if you trust that user",
                self.root.display(),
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
    fn repair_node_counter(&self, only_damaged: bool) -> Result<usize, IpcError> {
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
                return Err(IpcError::Domain {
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

/// A node of one role, with the role's lock: the lock (an `flock` on
/// `<domain root>/<instance>.<role>.lock`, released by the kernel when the process dies, even
/// by SIGKILL) makes "one process per role and instance" atomic; the node registry alone is
/// only checked, and two processes starting at the same instant both passed the check.
pub struct RoleNode {
    node: Node<Svc>,
    _lock: Option<InstanceLock>,
}

impl core::ops::Deref for RoleNode {
    type Target = Node<Svc>;
    fn deref(&self) -> &Node<Svc> {
        &self.node
    }
}

/// An exclusive lock held for the life of this value (see [`RoleNode`]).
#[derive(Debug)]
pub struct InstanceLock {
    _file: std::fs::File,
    path: std::path::PathBuf,
}

impl InstanceLock {
    /// The lock file.
    pub fn path(&self) -> &std::path::Path {
        &self.path
    }
}

/// What [`Instance::peer`] found.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Peer {
    /// A live process holds the role.
    Alive,
    /// Its process died without cleaning up (its leftovers were just removed).
    Dead,
    /// No such process (it exited cleanly, or never started).
    Absent,
}

/// Services and nodes of one named loop instance.
#[derive(Debug, Clone)]
pub struct Instance {
    name: String,
    domain: Domain,
    /// Open the loop's services whatever fuzzyloop build created them ([`Instance::any_build`]).
    any_build: bool,
}

fn service_err(what: &'static str, service: &str, e: impl Debug) -> IpcError {
    IpcError::Service {
        what,
        service: service.to_string(),
        reason: format!("{e:?}"),
    }
}

fn check_instance_name(name: &str) -> Result<(), IpcError> {
    if name.is_empty()
        || name.len() > 64
        || !name
            .chars()
            .all(|c| c.is_ascii_alphanumeric() || c == '-' || c == '_')
    {
        return Err(IpcError::InvalidInstance(name.to_string()));
    }
    Ok(())
}

impl Instance {
    /// An instance name (checked) in this process's [`Domain`].
    pub fn new(name: &str) -> Result<Self, IpcError> {
        check_instance_name(name)?;
        Self::in_domain(name, Domain::from_env()?)
    }

    /// An instance name (checked) in the given domain.
    pub fn in_domain(name: &str, domain: Domain) -> Result<Self, IpcError> {
        check_instance_name(name)?;
        // iceoryx2's own notices (e.g. "no config file, defaults used") are not for our users.
        set_log_level(LogLevel::Error);
        Ok(Self {
            name: name.to_string(),
            domain,
            any_build: false,
        })
    }

    /// For an external peer (the client crate, the C helper): open the loop's services
    /// whichever fuzzyloop build created them. What binds a peer to the loop is the wire
    /// contract: n and the sample version (checked here) and the sample types' names, sizes
    /// and alignments (checked by iceoryx2); the build id binds only the loop's own three
    /// processes to each other (docs/interop.md, "Services").
    pub fn any_build(mut self) -> Self {
        self.any_build = true;
        self
    }

    /// The instance name.
    pub fn name(&self) -> &str {
        &self.name
    }

    /// Its domain.
    pub fn domain(&self) -> &Domain {
        &self.domain
    }

    fn service(&self, what: &str) -> String {
        format!("fuzzyloop/{}/{what}", self.name)
    }

    fn node_name(&self, role: Role) -> String {
        format!("fuzzyloop.{}.{}", self.name, role.as_str())
    }

    /// The instances that have iceoryx2 services on this machine (service discovery of
    /// `fuzzyloop/<instance>/…`), sorted, each with its service names. An instance whose
    /// processes all died may still be listed until a new node cleans up after it: check
    /// [`Instance::running`].
    pub fn discover() -> Vec<(Instance, Vec<String>)> {
        Self::discover_in(&Domain::visible(None).0)
    }

    /// [`Instance::discover`] in the given domains.
    pub fn discover_in(domains: &[Domain]) -> Vec<(Instance, Vec<String>)> {
        set_log_level(LogLevel::Error);
        let domains = domains.to_vec();
        let mut out = Vec::new();
        for d in domains {
            let mut found: std::collections::BTreeMap<String, Vec<String>> = Default::default();
            let _ = Svc::list(&d.config, |s| {
                let name = s.static_details.name().as_str().to_string();
                let inst = name
                    .strip_prefix("fuzzyloop/")
                    .and_then(|rest| rest.split_once('/'))
                    .map(|(i, _)| i.to_string());
                if let Some(i) = inst {
                    found.entry(i).or_default().push(name);
                }
                CallbackProgression::Continue
            });
            out.extend(found.into_iter().filter_map(|(name, services)| {
                Instance::in_domain(&name, d.clone())
                    .ok()
                    .map(|i| (i, services))
            }));
        }
        out
    }

    /// PID of a live process holding `role` in this instance, if any: the holder of the
    /// role's lock (`<root>/<instance>.<role>.lock`), which only a process of this domain's
    /// user can take and the kernel releases when it dies. Not the iceoryx2 node registry: any
    /// process of the user can make a node *named* like a role (issue 24, item 2).
    pub fn running(&self, role: Role) -> Option<i32> {
        self.lock_holder(role.as_str())
    }

    /// The pid holding the lock `<root>/<instance>.<what>.lock` (flock), from /proc/locks:
    /// looked up without taking it, so a process starting at this instant is not disturbed.
    pub fn lock_holder(&self, what: &str) -> Option<i32> {
        use std::os::unix::fs::MetadataExt;
        let path = self.domain.root.join(format!("{}.{what}.lock", self.name));
        let md = std::fs::symlink_metadata(&path).ok()?;
        if !md.is_file() {
            return None;
        }
        // glibc's major()/minor() of st_dev, as /proc/locks prints them (hex).
        let dev = md.dev();
        let major = ((dev >> 8) & 0xfff) | ((dev >> 32) & !0xfff);
        let minor = (dev & 0xff) | ((dev >> 12) & !0xff);
        let want = format!("{major:02x}:{minor:02x}:{}", md.ino());
        let locks = std::fs::read_to_string("/proc/locks").ok()?;
        // "1: FLOCK  ADVISORY  WRITE <pid> <maj:min:ino> 0 EOF" (waiters: "1: -> FLOCK …").
        locks.lines().find_map(|line| {
            let f: Vec<&str> = line.split_whitespace().collect();
            (f.len() >= 6 && f[1] == "FLOCK" && f[5] == want)
                .then(|| f[4].parse::<i32>().ok())
                .flatten()
        })
    }

    /// Names of this instance's services still registered (none after a clean exit).
    pub fn services(&self) -> Vec<String> {
        let prefix = format!("fuzzyloop/{}/", self.name);
        let mut found = Vec::new();
        let _ = Svc::list(&self.domain.config, |s| {
            let name = s.static_details.name().as_str().to_string();
            if name.starts_with(&prefix) {
                found.push(name);
            }
            CallbackProgression::Continue
        });
        found
    }

    /// Take the exclusive lock `<root>/<instance>.<what>.lock` without waiting; `role` names
    /// the holder in the error.
    pub fn lock(&self, what: &str, role: &'static str) -> Result<InstanceLock, IpcError> {
        use std::os::fd::AsRawFd;
        use std::os::unix::fs::OpenOptionsExt;
        let path = self.domain.root.join(format!("{}.{what}.lock", self.name));
        let file = std::fs::OpenOptions::new()
            .create(true)
            .truncate(false)
            .write(true)
            .mode(0o600)
            // Never through a symlink someone planted in the root.
            .custom_flags(libc::O_NOFOLLOW)
            .open(&path)
            .map_err(|e| IpcError::Domain {
                path: path.display().to_string(),
                reason: format!("cannot open the instance lock: {e}"),
            })?;
        // SAFETY: flock on a file descriptor we own; no memory is passed.
        if unsafe { libc::flock(file.as_raw_fd(), libc::LOCK_EX | libc::LOCK_NB) } != 0 {
            let e = std::io::Error::last_os_error();
            if e.raw_os_error() != Some(libc::EWOULDBLOCK) {
                return Err(IpcError::Domain {
                    path: path.display().to_string(),
                    reason: format!("cannot lock the instance lock: {e}"),
                });
            }
            let role_pid = match what {
                "plant" => self.running(Role::Plant),
                "controller" => self.running(Role::Controller),
                "logger" => self.running(Role::Logger),
                _ => None,
            };
            return Err(IpcError::AlreadyRunning {
                instance: self.name.clone(),
                role,
                pid: role_pid,
            });
        }
        Ok(InstanceLock { _file: file, path })
    }

    /// Create this process's node: refuses if the role is taken by a live process (atomically,
    /// by the role's lock), and removes what dead nodes (crashed runs) left. Signals are left
    /// to the caller.
    pub fn node(&self, role: Role) -> Result<RoleNode, IpcError> {
        let lock = if role != Role::Monitor {
            // The lock alone decides: a live node merely *named* like the role (any process of
            // this user can make one) does not block it.
            Some(self.lock(role.as_str(), role.as_str())?)
        } else {
            None
        };
        let name = self.node_name(role);
        let node_name: NodeName = name.as_str().try_into().map_err(|e| IpcError::Node {
            name: name.clone(),
            root: self.domain.root.display().to_string(),
            reason: format!("{e:?}"),
        })?;
        // A truncated counter is replaced before iceoryx2 would wait on it.
        self.domain.repair_node_counter(true)?;
        let create = || {
            NodeBuilder::new()
                .name(&node_name)
                .config(&self.domain.config)
                .signal_handling_mode(SignalHandlingMode::Disabled)
                .create::<Svc>()
        };
        // iceoryx2's node counter is world-writable: a corrupted one (another user truncated
        // or overwrote it) makes every node creation fail. Replace ours once and retry.
        let node = match create() {
            Ok(n) => n,
            Err(first) => match self.domain.repair_node_counter(false)? {
                0 => Err(first),
                _ => create(),
            }
            .map_err(|e| IpcError::Node {
                name: name.clone(),
                root: self.domain.root.display().to_string(),
                reason: format!("{e:?}"),
            })?,
        };
        node.try_cleanup_dead_nodes();
        Ok(RoleNode { node, _lock: lock })
    }

    /// Whether the process of `role` is alive, dead (crashed: its node is still registered but
    /// its monitoring token is gone, which the kernel guarantees even after SIGKILL) or absent
    /// (exited cleanly, or never started); what dead processes left is removed, so that their
    /// ports stop counting as peers. Not for the real-time path: it reads the registry (the
    /// controller and the logger call it only after `ipc.peer_timeout` without states).
    pub fn peer(&self, node: &Node<Svc>, role: Role) -> Peer {
        // Alive is decided by the role's lock (held by the process, released by the kernel
        // even after SIGKILL), not by a node's name: a foreign node named like the role must
        // not keep a dead plant "alive" (issue 24, item 2). The registry then tells a crash
        // (its node left behind, cleaned up here) from a clean exit.
        let holder = self.lock_holder(role.as_str());
        let want = self.node_name(role);
        let mut found = Peer::Absent;
        let _ = Node::<Svc>::list(&self.domain.config, |state| {
            let (view_name, alive) = match &state {
                NodeState::Alive(v) => (
                    v.details().as_ref().map(|d| d.name().as_str().to_string()),
                    true,
                ),
                NodeState::Dead(v) => (
                    v.details().as_ref().map(|d| d.name().as_str().to_string()),
                    false,
                ),
                _ => (None, false),
            };
            if !alive && view_name.as_deref() == Some(want.as_str()) {
                found = Peer::Dead;
            }
            CallbackProgression::Continue
        });
        node.try_cleanup_dead_nodes();
        if holder.is_some() {
            Peer::Alive
        } else {
            found
        }
    }

    fn attributes<const N: usize>(&self) -> (AttributeSpecifier, AttributeVerifier) {
        let dof = N.to_string();
        let ver = SAMPLE_VERSION.to_string();
        let kv = |k: &str, v: &str| -> Result<_, ()> {
            Ok((k.try_into().map_err(|_| ())?, v.try_into().map_err(|_| ())?))
        };
        let (Ok((dk, dv)), Ok((vk, vv)), Ok((bk, bv))) = (
            kv(service::ATTR_DOF, &dof),
            kv(service::ATTR_VERSION, &ver),
            kv(service::ATTR_BUILD, build_id()),
        ) else {
            return (AttributeSpecifier::new(), AttributeVerifier::new());
        };
        let spec = AttributeSpecifier::new()
            .define(&dk, &dv)
            .and_then(|s| s.define(&vk, &vv))
            .and_then(|s| s.define(&bk, &bv))
            .unwrap_or_default();
        let ver = AttributeVerifier::new()
            .require(&dk, &dv)
            .and_then(|v| v.require(&vk, &vv))
            .and_then(|v| {
                if self.any_build {
                    Ok(v)
                } else {
                    v.require(&bk, &bv)
                }
            })
            .unwrap_or_default();
        (spec, ver)
    }

    /// What the existing service `name` declares about itself: (n, sample version, build),
    /// "?" for what it does not declare.
    fn declared(&self, name: &str) -> Option<[String; 3]> {
        let mut out = None;
        let _ = Svc::list(&self.domain.config, |details| {
            let sc: &StaticConfig = &details.static_details;
            if sc.name().as_str() == name {
                let get = |k: &str| -> String {
                    let Ok(key) = k.try_into() else {
                        return "?".into();
                    };
                    sc.attributes()
                        .key_value(&key, 0)
                        .map(|v| v.to_string())
                        .unwrap_or_else(|| "?".into())
                };
                out = Some([
                    get(service::ATTR_DOF),
                    get(service::ATTR_VERSION),
                    get(service::ATTR_BUILD),
                ]);
                return CallbackProgression::Stop;
            }
            CallbackProgression::Continue
        });
        out
    }

    /// Why opening `name` with our attributes failed: another n / sample version, else
    /// another build.
    fn mismatch<const N: usize>(&self, name: String) -> IpcError {
        match self.declared(&name) {
            Some([dof, ver, build])
                if dof == N.to_string() && ver == SAMPLE_VERSION.to_string() =>
            {
                IpcError::BuildMismatch {
                    instance: self.name.clone(),
                    service: name,
                    theirs: if build == "?" {
                        "(none declared: a build from before build ids)".into()
                    } else {
                        build
                    },
                    ours: build_id().to_string(),
                }
            }
            Some([dof, ver, _]) => IpcError::DimensionMismatch {
                theirs: format!("n = {dof}, sample version {ver}"),
                service: name,
                ours_dof: N,
            },
            None => IpcError::DimensionMismatch {
                theirs: "another n or sample version".into(),
                service: name,
                ours_dof: N,
            },
        }
    }

    fn pubsub<T: Debug + ZeroCopySend + Copy, const N: usize>(
        &self,
        node: &Node<Svc>,
        what: &'static str,
        max_buffer: usize,
    ) -> Result<PubSubFactory<Svc, T, ()>, IpcError> {
        let name = self.service(what);
        let sname: ServiceName = name
            .as_str()
            .try_into()
            .map_err(|e| service_err("service name", &name, e))?;
        let (spec, verifier) = self.attributes::<N>();
        // One QoS for every opener and creator, so any process may be first.
        let builder = || {
            node.service_builder(&sname)
                .publish_subscribe::<T>()
                .enable_safe_overflow(qos::SAFE_OVERFLOW)
                .subscriber_max_buffer_size(max_buffer)
                .subscriber_max_borrowed_samples(qos::MAX_BORROWED_SAMPLES)
                .history_size(qos::HISTORY_SIZE)
                // One publisher per stream (the plant's states and status, the controller's
                // commands): a second local process cannot join the loop's streams while their
                // owner is connected (the trust boundary's first line; the engine also binds
                // each stream to its sender).
                .max_publishers(qos::MAX_PUBLISHERS)
                .max_subscribers(qos::MAX_SUBSCRIBERS)
                .max_nodes(qos::MAX_NODES)
        };
        let open = builder().open_with_attributes(&verifier);
        use iceoryx2::service::builder::publish_subscribe::{
            PublishSubscribeCreateError, PublishSubscribeOpenError,
        };
        match open {
            // Opening only requires "at least" our QoS: a service someone else created with room
            // for more publishers is not ours.
            Ok(f) if f.static_config().max_publishers() != qos::MAX_PUBLISHERS => Err(IpcError::Service {
                what: "service",
                service: name,
                reason: format!(
                    "it allows {} publishers, a fuzzyloop stream allows exactly one: it was created by another program; stop that program (or pick another --instance) and start again",
                    f.static_config().max_publishers()
                ),
            }),
            Ok(f) => Ok(f),
            Err(PublishSubscribeOpenError::DoesNotExist) => {
                let created = builder().create_with_attributes(&spec);
                match created {
                    Ok(f) => Ok(f),
                    // Lost a race with a peer starting at the same moment: open what it made.
                    Err(PublishSubscribeCreateError::AlreadyExists) => {
                        self.pubsub::<T, N>(node, what, max_buffer)
                    }
                    Err(e) => Err(service_err("service", &name, e)),
                }
            }
            Err(
                PublishSubscribeOpenError::IncompatibleTypes
                | PublishSubscribeOpenError::IncompatibleAttributes,
            ) => Err(self.mismatch::<N>(name)),
            Err(PublishSubscribeOpenError::DoesNotSupportRequestedMinBufferSize) => Err(IpcError::Service {
                what: "service",
                service: name,
                reason: format!(
                    "the running instance was set up with a smaller buffer than ipc.logger_buffer = {max_buffer}; give all three processes the same config"
                ),
            }),
            Err(PublishSubscribeOpenError::InsufficientPermissions) => Err(IpcError::Service {
                what: "service",
                service: name,
                reason: "it belongs to another user (iceoryx2 files are owner-only); run as the loop's user".into(),
            }),
            Err(e) => Err(service_err("service", &name, e)),
        }
    }

    /// The event service `what`, with the attribute and QoS checks of [`Self::pubsub`]: our
    /// attributes (n 0, sample version, build) are required, and a service that someone
    /// created with other QoS (a deadline, more notifiers, notifier events) is refused, naming
    /// what differs.
    fn event(
        &self,
        node: &Node<Svc>,
        what: &'static str,
    ) -> Result<iceoryx2::service::port_factory::event::PortFactory<Svc>, IpcError> {
        use iceoryx2::service::builder::event::{EventCreateError, EventOpenError};
        let name = self.service(what);
        let sname: ServiceName = name
            .as_str()
            .try_into()
            .map_err(|e| service_err("event name", &name, e))?;
        let (spec, verifier) = self.attributes::<0>();
        let builder = || {
            node.service_builder(&sname)
                .event()
                .max_listeners(qos::EVENT_MAX_LISTENERS)
                .max_notifiers(qos::EVENT_MAX_NOTIFIERS)
                .max_nodes(qos::EVENT_MAX_NODES)
                // Verified on open: a service with a deadline is refused (IncompatibleDeadline).
                .disable_deadline()
        };
        let foreign = |reason: String| {
            IpcError::Service {
            what: "event",
            service: name.clone(),
            reason: format!(
                "{reason}: it was created by another program; stop that program (or pick another --instance) and start again"
            ),
        }
        };
        match builder().open_with_attributes(&verifier) {
            Ok(f) => {
                let c = f.static_config();
                let mut differs = Vec::new();
                if c.max_notifiers() != qos::EVENT_MAX_NOTIFIERS {
                    differs.push(format!(
                        "max_notifiers {} (fuzzyloop: {})",
                        c.max_notifiers(),
                        qos::EVENT_MAX_NOTIFIERS
                    ));
                }
                if let Some(d) = c.deadline() {
                    differs.push(format!("deadline {d:?} (fuzzyloop: none)"));
                }
                for (k, v) in [
                    ("notifier_created_event", c.notifier_created_event()),
                    ("notifier_dropped_event", c.notifier_dropped_event()),
                    ("notifier_dead_event", c.notifier_dead_event()),
                ] {
                    if let Some(v) = v {
                        differs.push(format!("{k} {v:?} (fuzzyloop: none)"));
                    }
                }
                if differs.is_empty() {
                    Ok(f)
                } else {
                    Err(foreign(format!("its QoS differs: {}", differs.join(", "))))
                }
            }
            Err(EventOpenError::DoesNotExist) => {
                match builder()
                    .disable_notifier_created_event()
                    .disable_notifier_dropped_event()
                    .disable_notifier_dead_event()
                    .create_with_attributes(&spec)
                {
                    Ok(f) => Ok(f),
                    Err(EventCreateError::AlreadyExists) => self.event(node, what),
                    Err(e) => Err(service_err("event", &name, e)),
                }
            }
            Err(EventOpenError::IncompatibleDeadline) => {
                Err(foreign("it has a deadline (fuzzyloop's event services have none)".into()))
            }
            Err(EventOpenError::IncompatibleAttributes) => Err(match self.declared(&name) {
                Some([_, ver, build]) if ver == SAMPLE_VERSION.to_string() && build != "?" => {
                    IpcError::BuildMismatch {
                        instance: self.name.clone(),
                        service: name.clone(),
                        theirs: build,
                        ours: build_id().to_string(),
                    }
                }
                _ => foreign(
                    "it does not declare fuzzyloop's attributes (sample version, build)".into(),
                ),
            }),
            Err(
                e @ (EventOpenError::DoesNotSupportRequestedAmountOfNotifiers
                | EventOpenError::DoesNotSupportRequestedAmountOfListeners
                | EventOpenError::DoesNotSupportRequestedAmountOfNodes
                | EventOpenError::IncompatibleNotifierCreatedEvent
                | EventOpenError::IncompatibleNotifierDroppedEvent
                | EventOpenError::IncompatibleNotifierDeadEvent),
            ) => Err(foreign(format!("its QoS differs ({e:?})"))),
            Err(EventOpenError::InsufficientPermissions) => Err(IpcError::Service {
                what: "event",
                service: name.clone(),
                reason: "it belongs to another user (iceoryx2 files are owner-only); run as the loop's user".into(),
            }),
            Err(e) => Err(service_err("event", &name, e)),
        }
    }

    fn listener(&self, node: &Node<Svc>, what: &'static str) -> Result<Listener<Svc>, IpcError> {
        self.event(node, what)?
            .listener_builder()
            .create()
            .map_err(|e| service_err("listener", what, e))
    }

    fn notifier(&self, node: &Node<Svc>, what: &'static str) -> Result<Notifier<Svc>, IpcError> {
        self.event(node, what)?
            .notifier_builder()
            .create()
            .map_err(|e| service_err("notifier", what, e))
    }

    /// The plant's ports.
    pub fn plant_ports<const N: usize>(
        &self,
        node: &Node<Svc>,
        logger_buffer: usize,
    ) -> Result<PlantPorts<N>, IpcError> {
        let buf = qos::stream_buffer(logger_buffer);
        let state = self.pubsub::<StateSample<N>, N>(node, service::STATE, buf)?;
        let command = self.pubsub::<CommandSample<N>, N>(node, service::COMMAND, buf)?;
        // The status service is the same for every n (dof attribute 0): a monitor need not know n.
        let status = self.pubsub::<LoopStatus, 0>(node, service::STATUS, qos::STATUS_BUFFER)?;
        Ok(PlantPorts {
            state_publisher: publisher(&state, "state")?,
            state_notifier: self.notifier(node, service::STATE_EVENT)?,
            command_subscriber: subscriber(&command, qos::PEER_BUFFER, "command")?,
            command_listener: self.listener(node, service::COMMAND_EVENT)?,
            status_publisher: publisher(&status, "status")?,
            command_service: command,
        })
    }

    /// The controller's ports.
    pub fn controller_ports<const N: usize>(
        &self,
        node: &Node<Svc>,
        logger_buffer: usize,
    ) -> Result<ControllerPorts<N>, IpcError> {
        let buf = qos::stream_buffer(logger_buffer);
        let state = self.pubsub::<StateSample<N>, N>(node, service::STATE, buf)?;
        let command = self.pubsub::<CommandSample<N>, N>(node, service::COMMAND, buf)?;
        Ok(ControllerPorts {
            state_subscriber: subscriber(&state, qos::PEER_BUFFER, "state")?,
            state_listener: self.listener(node, service::STATE_EVENT)?,
            command_publisher: publisher(&command, "command")?,
            command_notifier: self.notifier(node, service::COMMAND_EVENT)?,
            state_service: state,
        })
    }

    /// The logger's ports: both streams with a large buffer.
    pub fn logger_ports<const N: usize>(
        &self,
        node: &Node<Svc>,
        logger_buffer: usize,
    ) -> Result<LoggerPorts<N>, IpcError> {
        let buf = qos::stream_buffer(logger_buffer);
        let state = self.pubsub::<StateSample<N>, N>(node, service::STATE, buf)?;
        let command = self.pubsub::<CommandSample<N>, N>(node, service::COMMAND, buf)?;
        Ok(LoggerPorts {
            state_subscriber: subscriber(&state, buf, "state")?,
            command_subscriber: subscriber(&command, buf, "command")?,
            state_service: state,
        })
    }

    /// The wire contract of this instance for n = `N` and `ipc.logger_buffer` (see
    /// [`Contract`]): what a third-party client configures to open its services.
    pub fn contract<const N: usize>(&self, logger_buffer: usize) -> Contract {
        use fuzzyloop_samples::type_name;
        let stream = qos::stream_buffer(logger_buffer);
        let pubsub = |what, tn, size, alignment, dof, buf| ServiceContract {
            what,
            name: self.service(what),
            pattern: "publish_subscribe",
            type_name: Some(tn),
            size,
            alignment,
            dof,
            subscriber_max_buffer_size: buf,
        };
        let event = |what| ServiceContract {
            what,
            name: self.service(what),
            pattern: "event",
            type_name: None,
            size: 0,
            alignment: 0,
            dof: 0,
            subscriber_max_buffer_size: 0,
        };
        Contract {
            instance: self.name.clone(),
            root_path: self.domain.config.global.root_path().to_string(),
            prefix: self.domain.prefix(),
            sample_version: SAMPLE_VERSION,
            dof: N,
            build: build_id().to_string(),
            services: vec![
                pubsub(
                    service::STATE,
                    type_name::<StateSample<N>>(),
                    core::mem::size_of::<StateSample<N>>(),
                    core::mem::align_of::<StateSample<N>>(),
                    N,
                    stream,
                ),
                pubsub(
                    service::COMMAND,
                    type_name::<CommandSample<N>>(),
                    core::mem::size_of::<CommandSample<N>>(),
                    core::mem::align_of::<CommandSample<N>>(),
                    N,
                    stream,
                ),
                pubsub(
                    service::STATUS,
                    type_name::<LoopStatus>(),
                    core::mem::size_of::<LoopStatus>(),
                    core::mem::align_of::<LoopStatus>(),
                    0,
                    qos::STATUS_BUFFER,
                ),
                event(service::STATE_EVENT),
                event(service::COMMAND_EVENT),
            ],
        }
    }

    /// A monitor's subscriber to the plant's live status.
    pub fn status_subscriber(
        &self,
        node: &Node<Svc>,
    ) -> Result<Subscriber<Svc, LoopStatus, ()>, IpcError> {
        subscriber(
            &self.pubsub::<LoopStatus, 0>(node, service::STATUS, qos::STATUS_BUFFER)?,
            qos::STATUS_BUFFER,
            "status",
        )
    }
}

fn publisher<T: Debug + ZeroCopySend + Copy>(
    f: &PubSubFactory<Svc, T, ()>,
    what: &'static str,
) -> Result<Publisher<Svc, T, ()>, IpcError> {
    use iceoryx2::port::publisher::PublisherCreateError;
    f.publisher_builder().create().map_err(|e| match e {
        PublisherCreateError::ExceedsMaxSupportedPublishers => IpcError::StreamTaken {
            service: f.name().to_string(),
        },
        e => service_err("publisher", what, e),
    })
}

fn subscriber<T: Debug + ZeroCopySend + Copy>(
    f: &PubSubFactory<Svc, T, ()>,
    buffer: usize,
    what: &'static str,
) -> Result<Subscriber<Svc, T, ()>, IpcError> {
    f.subscriber_builder()
        .buffer_size(buffer)
        .create()
        .map_err(|e| service_err("subscriber", what, e))
}

fn publish<T: Debug + ZeroCopySend + Copy>(
    p: &Publisher<Svc, T, ()>,
    value: T,
    service: &'static str,
) -> Result<usize, IpcError> {
    let sample = p.loan_uninit().map_err(|e| IpcError::Send {
        service,
        reason: format!("{e:?}"),
    })?;
    sample
        .write_payload(value)
        .send()
        .map_err(|e| IpcError::Send {
            service,
            reason: format!("{e:?}"),
        })
}

fn receive<T: Debug + ZeroCopySend + Copy>(
    s: &Subscriber<Svc, T, ()>,
    service: &'static str,
) -> Result<Option<(T, SenderId)>, IpcError> {
    match s.receive() {
        Ok(Some(sample)) => Ok(Some((*sample, SenderId(sample.origin().value())))),
        Ok(None) => Ok(None),
        Err(e) => Err(IpcError::Receive {
            service,
            reason: format!("{e:?}"),
        }),
    }
}

/// Ports of the plant emulator.
pub struct PlantPorts<const N: usize> {
    state_publisher: Publisher<Svc, StateSample<N>, ()>,
    state_notifier: Notifier<Svc>,
    command_subscriber: Subscriber<Svc, CommandSample<N>, ()>,
    command_listener: Listener<Svc>,
    status_publisher: Publisher<Svc, LoopStatus, ()>,
    command_service: PubSubFactory<Svc, CommandSample<N>, ()>,
}

impl<const N: usize> PlantPorts<N> {
    /// Publish x_k and wake the controller.
    #[inline]
    pub fn publish_state(&self, s: StateSample<N>) -> Result<(), IpcError> {
        self.publish_state_quietly(s)?;
        self.notify_state()
    }

    /// Publish x_k without waking anyone (the spin strategy: the controller is polling).
    #[inline]
    pub fn publish_state_quietly(&self, s: StateSample<N>) -> Result<(), IpcError> {
        publish(&self.state_publisher, s, "state").map(|_| ())
    }

    /// Wake the controller's event wait.
    #[inline]
    pub fn notify_state(&self) -> Result<(), IpcError> {
        self.state_notifier
            .notify()
            .map(|_| ())
            .map_err(|e| IpcError::Send {
                service: "state-event",
                reason: format!("{e:?}"),
            })
    }

    /// Next queued command, if any.
    #[inline]
    pub fn try_receive_command(&self) -> Result<Option<(CommandSample<N>, SenderId)>, IpcError> {
        receive(&self.command_subscriber, "command")
    }

    /// Block until a command event or `timeout`; true if woken by an event.
    #[inline]
    pub fn wait_command_event(&self, timeout: core::time::Duration) -> bool {
        let mut woke = false;
        let _ = self
            .command_listener
            .timed_wait(|_| woke = true, event_wait_timeout(timeout));
        woke
    }

    /// Consume the command events already signalled (without blocking): after a command was
    /// taken by polling, so that the next event wait does not wake for it again.
    #[inline]
    pub fn drain_command_events(&self) {
        let _ = self.command_listener.try_wait(|_| {});
    }

    /// Connect the state publisher and notifier to the subscribers and listeners that exist
    /// now (iceoryx2 otherwise connects, and allocates, at the next send): for a controller
    /// that joined after these ports were made, e.g. an external one. Outside the loop.
    pub fn connect_peers(&self) {
        use iceoryx2::port::update_connections::UpdateConnections;
        let _ = self.state_publisher.update_connections();
        let _ = self.state_notifier.update_connections();
    }

    /// Number of command publishers (a controller is connected when ≥ 1).
    pub fn command_publishers(&self) -> usize {
        self.command_service.dynamic_config().number_of_publishers()
    }

    /// Publish live counters.
    pub fn publish_status(&self, s: LoopStatus) -> Result<(), IpcError> {
        publish(&self.status_publisher, s, "status").map(|_| ())
    }
}

/// Ports of the controller.
pub struct ControllerPorts<const N: usize> {
    state_subscriber: Subscriber<Svc, StateSample<N>, ()>,
    state_listener: Listener<Svc>,
    command_publisher: Publisher<Svc, CommandSample<N>, ()>,
    command_notifier: Notifier<Svc>,
    state_service: PubSubFactory<Svc, StateSample<N>, ()>,
}

impl<const N: usize> ControllerPorts<N> {
    /// Block until a state event or `timeout`; true if woken by an event.
    #[inline]
    pub fn wait_state_event(&self, timeout: core::time::Duration) -> bool {
        let mut woke = false;
        let _ = self
            .state_listener
            .timed_wait(|_| woke = true, event_wait_timeout(timeout));
        woke
    }

    /// Next queued state and its sender, if any.
    #[inline]
    pub fn try_receive_state(&self) -> Result<Option<(StateSample<N>, SenderId)>, IpcError> {
        receive(&self.state_subscriber, "state")
    }

    /// A state is queued (not taken): the spin strategy's poll.
    #[inline]
    pub fn has_state(&self) -> bool {
        self.state_subscriber.has_samples().unwrap_or(false)
    }

    /// Consume the state events already signalled (without blocking), after a state was
    /// found by polling.
    #[inline]
    pub fn drain_state_events(&self) {
        let _ = self.state_listener.try_wait(|_| {});
    }

    /// Publish u_k and wake the plant.
    #[inline]
    pub fn publish_command(&self, c: CommandSample<N>) -> Result<(), IpcError> {
        publish(&self.command_publisher, c, "command")?;
        self.command_notifier
            .notify()
            .map(|_| ())
            .map_err(|e| IpcError::Send {
                service: "command-event",
                reason: format!("{e:?}"),
            })
    }

    /// Number of state publishers (the plant is there when ≥ 1).
    pub fn state_publishers(&self) -> usize {
        self.state_service.dynamic_config().number_of_publishers()
    }
}

/// Ports of the logger.
pub struct LoggerPorts<const N: usize> {
    state_subscriber: Subscriber<Svc, StateSample<N>, ()>,
    command_subscriber: Subscriber<Svc, CommandSample<N>, ()>,
    state_service: PubSubFactory<Svc, StateSample<N>, ()>,
}

impl<const N: usize> LoggerPorts<N> {
    /// Next queued state and its sender, if any.
    pub fn try_receive_state(&self) -> Result<Option<(StateSample<N>, SenderId)>, IpcError> {
        receive(&self.state_subscriber, "state")
    }

    /// Next queued command and its sender, if any.
    pub fn try_receive_command(&self) -> Result<Option<(CommandSample<N>, SenderId)>, IpcError> {
        receive(&self.command_subscriber, "command")
    }

    /// Number of state publishers (the plant is there when ≥ 1).
    pub fn state_publishers(&self) -> usize {
        self.state_service.dynamic_config().number_of_publishers()
    }
}
