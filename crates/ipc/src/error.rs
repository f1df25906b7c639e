//! The errors, one enum per operation (as iceoryx2 does): setting up a domain, naming an
//! instance, taking a role's lock, creating a node, opening the ports; and, for the loop's own
//! path, [`SendError`] and [`ReceiveError`], which are `Copy` and never allocate. Each setup
//! error says what to do.

use fuzzyloop_samples::SAMPLE_VERSION;

/// The domain's root directory (or a file in it) is unusable.
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
#[error("iceoryx2 root directory {path}: {reason}")]
pub struct DomainError {
    /// The directory (or lock file).
    pub path: String,
    /// What is wrong and what to do.
    pub reason: String,
}

/// [`Instance::new`](crate::Instance::new) / [`Instance::in_domain`](crate::Instance::in_domain)
/// failed.
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
pub enum InstanceError {
    /// The instance name is not usable as part of a service name.
    #[error("invalid instance name {0:?}: use 1 to 64 characters of [A-Za-z0-9_-]")]
    InvalidName(String),
    /// This process's domain is unusable.
    #[error(transparent)]
    Domain(#[from] DomainError),
}

/// [`Instance::lock`](crate::Instance::lock) failed.
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
pub enum LockError {
    /// Another live process already holds the lock (has this role in this instance).
    #[error("instance {instance:?} already has a running {role}{}; stop it first or pick another --instance", pid.map(|p| format!(" (pid {p})")).unwrap_or_default())]
    AlreadyRunning {
        /// Instance.
        instance: String,
        /// Role.
        role: &'static str,
        /// Its PID, when its node is registered.
        pid: Option<i32>,
    },
    /// The lock file cannot be opened or locked.
    #[error(transparent)]
    Domain(#[from] DomainError),
}

/// [`Instance::node`](crate::Instance::node) failed.
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
pub enum NodeError {
    /// The role is taken, or its lock unusable.
    #[error(transparent)]
    Lock(#[from] LockError),
    /// The domain's node counter is another user's.
    #[error(transparent)]
    Domain(#[from] DomainError),
    /// iceoryx2 could not create the node (permissions of /dev/shm, …).
    #[error("cannot create iceoryx2 node {name}: {reason}; check that /dev/shm and the instance's iceoryx2 root {root} are writable by this user")]
    Create {
        /// Node name.
        name: String,
        /// The domain's root directory.
        root: String,
        /// iceoryx2's reason.
        reason: String,
    },
}

/// Opening a role's ports (`plant_ports`, `controller_ports`, `logger_ports`,
/// `status_subscriber`) failed.
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
pub enum PortsError {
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
}

/// A send of the loop (a sample, or the wake-up event after it) failed. `Copy`, with
/// iceoryx2's own `Copy` cause: the loop's error path formats and allocates nothing.
#[derive(Debug, Clone, Copy, PartialEq, Eq, thiserror::Error)]
pub enum SendError {
    /// No sample could be loaned from the publisher's shared memory.
    #[error("cannot send on {service}: no sample to loan ({cause:?})")]
    Loan {
        /// Service suffix.
        service: &'static str,
        /// iceoryx2's cause.
        cause: iceoryx2::port::LoanError,
    },
    /// The loaned sample could not be delivered.
    #[error("cannot send on {service}: {cause:?}")]
    Send {
        /// Service suffix.
        service: &'static str,
        /// iceoryx2's cause.
        cause: iceoryx2::port::SendError,
    },
    /// The wake-up event could not be signalled.
    #[error("cannot notify {service}: {cause:?}")]
    Notify {
        /// Event service suffix.
        service: &'static str,
        /// iceoryx2's cause.
        cause: iceoryx2::port::notifier::NotifierNotifyError,
    },
}

/// A receive of the loop failed. `Copy`, as [`SendError`].
#[derive(Debug, Clone, Copy, PartialEq, Eq, thiserror::Error)]
#[error("cannot receive on {service}: {cause:?}")]
pub struct ReceiveError {
    /// Service suffix.
    pub service: &'static str,
    /// iceoryx2's cause.
    pub cause: iceoryx2::port::ReceiveError,
}

/// A send or a receive of the loop failed: the error of a link that does both (the plant's
/// engine link). `Copy`.
#[derive(Debug, Clone, Copy, PartialEq, Eq, thiserror::Error)]
pub enum LoopIoError {
    /// See [`SendError`].
    #[error(transparent)]
    Send(#[from] SendError),
    /// See [`ReceiveError`].
    #[error(transparent)]
    Receive(#[from] ReceiveError),
}
