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

mod contract;
mod domain;
mod error;
mod instance;
mod open;
mod ports;

pub use contract::{Contract, ServiceContract};
pub use domain::{user_name, Domain, IPC_ROOT_ENV, UNITS_ROOT};
pub use error::{
    DomainError, InstanceError, LockError, LoopIoError, NodeError, PortsError, ReceiveError,
    SendError,
};
pub use fuzzyloop_samples::SenderId;
pub use fuzzyloop_samples::{CoarseHistogram, LoopStatus};
pub use iceoryx2::node::Node as Iox2Node;
use iceoryx2::prelude::*;
pub use instance::{Instance, InstanceLock, Peer, Role, RoleNode};
pub use ports::{wait_event, ControllerPorts, LoggerPorts, PlantPorts, Preloan, Tap};

/// The iceoryx2 service flavour: inter-process, shared memory in /dev/shm.
pub type Svc = ipc::Service;

/// This build: crate version + git commit (+ `-dirty`), or the version alone without git
/// (build.rs). Every pub-sub service of an instance carries it as `fuzzyloop.build`; processes
/// of another build refuse to open them ([`PortsError::BuildMismatch`]).
pub const BUILD_ID: &str = env!("FUZZYLOOP_BUILD_ID");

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

#[cfg(test)]
mod tests;
