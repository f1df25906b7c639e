//! Opening an instance's services and making each role's ports: one QoS for creators and
//! openers, the attribute checks (n, sample version, build) and the refusal, naming what
//! differs, of a service someone else created.

use crate::error::PortsError;
use crate::ports::{ControllerPorts, LoggerPorts, PlantPorts, Tap};
use crate::{build_id, qos, service, Instance, Svc};
use fuzzyloop_samples::{CommandSample, LoopStatus, StateSample, SAMPLE_VERSION};
use iceoryx2::port::listener::Listener;
use iceoryx2::port::notifier::Notifier;
use iceoryx2::port::publisher::Publisher;
use iceoryx2::port::subscriber::Subscriber;
use iceoryx2::prelude::*;
use iceoryx2::service::attribute::{AttributeSpecifier, AttributeVerifier};
use iceoryx2::service::port_factory::publish_subscribe::PortFactory as PubSubFactory;
use iceoryx2::service::static_config::StaticConfig;
use std::fmt::Debug;

fn service_err(what: &'static str, service: &str, e: impl Debug) -> PortsError {
    PortsError::Service {
        what,
        service: service.to_string(),
        reason: format!("{e:?}"),
    }
}

impl Instance {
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
    fn mismatch<const N: usize>(&self, name: String) -> PortsError {
        match self.declared(&name) {
            Some([dof, ver, build])
                if dof == N.to_string() && ver == SAMPLE_VERSION.to_string() =>
            {
                PortsError::BuildMismatch {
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
            Some([dof, ver, _]) => PortsError::DimensionMismatch {
                theirs: format!("n = {dof}, sample version {ver}"),
                service: name,
                ours_dof: N,
            },
            None => PortsError::DimensionMismatch {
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
    ) -> Result<PubSubFactory<Svc, T, ()>, PortsError> {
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
            Ok(f) if f.static_config().max_publishers() != qos::MAX_PUBLISHERS => Err(PortsError::Service {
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
            Err(PublishSubscribeOpenError::DoesNotSupportRequestedMinBufferSize) => Err(PortsError::Service {
                what: "service",
                service: name,
                reason: format!(
                    "the running instance was set up with a smaller buffer than ipc.logger_buffer = {max_buffer}; give all three processes the same config"
                ),
            }),
            Err(PublishSubscribeOpenError::InsufficientPermissions) => Err(PortsError::Service {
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
    ) -> Result<iceoryx2::service::port_factory::event::PortFactory<Svc>, PortsError> {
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
            PortsError::Service {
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
                    PortsError::BuildMismatch {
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
            Err(EventOpenError::InsufficientPermissions) => Err(PortsError::Service {
                what: "event",
                service: name.clone(),
                reason: "it belongs to another user (iceoryx2 files are owner-only); run as the loop's user".into(),
            }),
            Err(e) => Err(service_err("event", &name, e)),
        }
    }

    fn listener(&self, node: &Node<Svc>, what: &'static str) -> Result<Listener<Svc>, PortsError> {
        self.event(node, what)?
            .listener_builder()
            .create()
            .map_err(|e| service_err("listener", what, e))
    }

    fn notifier(&self, node: &Node<Svc>, what: &'static str) -> Result<Notifier<Svc>, PortsError> {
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
    ) -> Result<PlantPorts<N>, PortsError> {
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
            next_state: crate::ports::Preloan::new(),
        })
    }

    /// The controller's ports.
    pub fn controller_ports<const N: usize>(
        &self,
        node: &Node<Svc>,
        logger_buffer: usize,
    ) -> Result<ControllerPorts<N>, PortsError> {
        let buf = qos::stream_buffer(logger_buffer);
        let state = self.pubsub::<StateSample<N>, N>(node, service::STATE, buf)?;
        let command = self.pubsub::<CommandSample<N>, N>(node, service::COMMAND, buf)?;
        Ok(ControllerPorts {
            state_subscriber: subscriber(&state, qos::PEER_BUFFER, "state")?,
            state_listener: self.listener(node, service::STATE_EVENT)?,
            command_publisher: publisher(&command, "command")?,
            command_notifier: self.notifier(node, service::COMMAND_EVENT)?,
            state_service: state,
            next_command: crate::ports::Preloan::new(),
        })
    }

    /// The logger's ports: both streams with a large buffer.
    pub fn logger_ports<const N: usize>(
        &self,
        node: &Node<Svc>,
        logger_buffer: usize,
    ) -> Result<LoggerPorts<N>, PortsError> {
        let buf = qos::stream_buffer(logger_buffer);
        let state = self.pubsub::<StateSample<N>, N>(node, service::STATE, buf)?;
        let command = self.pubsub::<CommandSample<N>, N>(node, service::COMMAND, buf)?;
        Ok(LoggerPorts {
            state_subscriber: subscriber(&state, buf, "state")?,
            command_subscriber: subscriber(&command, buf, "command")?,
            state_service: state,
        })
    }

    /// A [`Tap`] of the `state` stream (subscriber + `state-event` listener), for a bridge.
    pub fn state_tap<const N: usize>(
        &self,
        node: &Node<Svc>,
        logger_buffer: usize,
    ) -> Result<Tap<StateSample<N>>, PortsError> {
        let buf = qos::stream_buffer(logger_buffer);
        let state = self.pubsub::<StateSample<N>, N>(node, service::STATE, buf)?;
        // The stream's whole bound, as the logger: a bridge is not real time and may be late.
        Ok(Tap {
            subscriber: subscriber(&state, buf, "state")?,
            listener: self.listener(node, service::STATE_EVENT)?,
            what: "state",
        })
    }

    /// A [`Tap`] of the `command` stream (subscriber + `command-event` listener), for a bridge.
    pub fn command_tap<const N: usize>(
        &self,
        node: &Node<Svc>,
        logger_buffer: usize,
    ) -> Result<Tap<CommandSample<N>>, PortsError> {
        let buf = qos::stream_buffer(logger_buffer);
        let command = self.pubsub::<CommandSample<N>, N>(node, service::COMMAND, buf)?;
        Ok(Tap {
            subscriber: subscriber(&command, buf, "command")?,
            listener: self.listener(node, service::COMMAND_EVENT)?,
            what: "command",
        })
    }

    /// A monitor's subscriber to the plant's live status.
    pub fn status_subscriber(
        &self,
        node: &Node<Svc>,
    ) -> Result<Subscriber<Svc, LoopStatus, ()>, PortsError> {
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
) -> Result<Publisher<Svc, T, ()>, PortsError> {
    use iceoryx2::port::publisher::PublisherCreateError;
    f.publisher_builder().create().map_err(|e| match e {
        PublisherCreateError::ExceedsMaxSupportedPublishers => PortsError::StreamTaken {
            service: f.name().to_string(),
        },
        e => service_err("publisher", what, e),
    })
}

fn subscriber<T: Debug + ZeroCopySend + Copy>(
    f: &PubSubFactory<Svc, T, ()>,
    buffer: usize,
    what: &'static str,
) -> Result<Subscriber<Svc, T, ()>, PortsError> {
    f.subscriber_builder()
        .buffer_size(buffer)
        .create()
        .map_err(|e| service_err("subscriber", what, e))
}
