//! A named loop instance ([`Instance`]): its nodes, the role locks that make "one process per
//! role" atomic, discovery and peer liveness.

use crate::domain::Domain;
use crate::error::{DomainError, InstanceError, LockError, NodeError};
use crate::Svc;
use iceoryx2::node::NodeView;
use iceoryx2::prelude::*;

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
    pub(crate) fn as_str(self) -> &'static str {
        match self {
            Self::Plant => "plant",
            Self::Controller => "controller",
            Self::Logger => "logger",
            Self::Monitor => "monitor",
        }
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
    pub(crate) name: String,
    pub(crate) domain: Domain,
    /// Open the loop's services whatever fuzzyloop build created them ([`Instance::any_build`]).
    pub(crate) any_build: bool,
}

fn check_instance_name(name: &str) -> Result<(), InstanceError> {
    if name.is_empty()
        || name.len() > 64
        || !name
            .chars()
            .all(|c| c.is_ascii_alphanumeric() || c == '-' || c == '_')
    {
        return Err(InstanceError::InvalidName(name.to_string()));
    }
    Ok(())
}

impl Instance {
    /// An instance name (checked) in this process's [`Domain`].
    pub fn new(name: &str) -> Result<Self, InstanceError> {
        check_instance_name(name)?;
        Self::in_domain(name, Domain::from_env()?)
    }

    /// An instance name (checked) in the given domain.
    pub fn in_domain(name: &str, domain: Domain) -> Result<Self, InstanceError> {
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

    pub(crate) fn service(&self, what: &str) -> String {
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
    pub fn lock(&self, what: &str, role: &'static str) -> Result<InstanceLock, LockError> {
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
            .map_err(|e| DomainError {
                path: path.display().to_string(),
                reason: format!("cannot open the instance lock: {e}"),
            })?;
        // flock(LOCK_EX | LOCK_NB) on Linux.
        if let Err(e) = file.try_lock() {
            if let std::fs::TryLockError::Error(e) = e {
                return Err(DomainError {
                    path: path.display().to_string(),
                    reason: format!("cannot lock the instance lock: {e}"),
                }
                .into());
            }
            let role_pid = match what {
                "plant" => self.running(Role::Plant),
                "controller" => self.running(Role::Controller),
                "logger" => self.running(Role::Logger),
                _ => None,
            };
            return Err(LockError::AlreadyRunning {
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
    pub fn node(&self, role: Role) -> Result<RoleNode, NodeError> {
        let lock = if role != Role::Monitor {
            // The lock alone decides: a live node merely *named* like the role (any process of
            // this user can make one) does not block it.
            Some(self.lock(role.as_str(), role.as_str())?)
        } else {
            None
        };
        let name = self.node_name(role);
        let node_name: NodeName = name.as_str().try_into().map_err(|e| NodeError::Create {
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
            .map_err(|e| NodeError::Create {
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
}
