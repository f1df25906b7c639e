//! The wire contract of an instance: what a third-party client configures to open its
//! services (`fuzzyloop interop`, docs/interop.md).

use crate::{build_id, qos, service, Instance};
use fuzzyloop_samples::{CommandSample, LoopStatus, StateSample, SAMPLE_VERSION};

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

impl Instance {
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
}
