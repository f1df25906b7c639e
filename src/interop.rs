//! `fuzzyloop interop`: the wire contract of an instance as JSON for third-party clients
//! (docs/interop.md). The facts come from `fuzzyloop_ipc` (`Instance::contract`, `qos`); this
//! only prints them, so a client need not recompute the domain's prefix.

use anyhow::Result;
use fuzzyloop_config::Config;
use fuzzyloop_engine::{with_dof, DofVisitor};
use fuzzyloop_ipc::{qos, service, Contract, Instance};
use serde_json::{json, Value};

struct Facts<'a> {
    instance: &'a Instance,
    logger_buffer: usize,
}

impl DofVisitor for Facts<'_> {
    type Output = Contract;
    fn visit<const N: usize>(self) -> Contract {
        self.instance.contract::<N>(self.logger_buffer)
    }
}

/// The contract of `instance` for the n and `ipc.logger_buffer` of `cfg`, as JSON.
pub fn contract_json(cfg: &Config, instance: &str) -> Result<Value> {
    let instance = Instance::new(instance)?;
    let c = with_dof(
        cfg.dof(),
        Facts {
            instance: &instance,
            logger_buffer: cfg.ipc.logger_buffer,
        },
    )?;
    let services: Vec<Value> = c
        .services
        .iter()
        .map(|s| match s.type_name {
            Some(tn) => json!({
                "what": s.what,
                "name": s.name,
                "pattern": s.pattern,
                "type_name": tn,
                "size": s.size,
                "alignment": s.alignment,
                "user_header": "()",
                "attributes": {
                    service::ATTR_DOF: s.dof.to_string(),
                    service::ATTR_VERSION: c.sample_version.to_string(),
                    service::ATTR_BUILD: c.build,
                },
                "max_publishers": qos::MAX_PUBLISHERS,
                "max_subscribers": qos::MAX_SUBSCRIBERS,
                "max_nodes": qos::MAX_NODES,
                "subscriber_max_borrowed_samples": qos::MAX_BORROWED_SAMPLES,
                "subscriber_max_buffer_size": s.subscriber_max_buffer_size,
                "history_size": qos::HISTORY_SIZE,
                "enable_safe_overflow": qos::SAFE_OVERFLOW,
            }),
            None => json!({
                "what": s.what,
                "name": s.name,
                "pattern": s.pattern,
                "max_listeners": qos::EVENT_MAX_LISTENERS,
                "max_notifiers": qos::EVENT_MAX_NOTIFIERS,
                "max_nodes": qos::EVENT_MAX_NODES,
            }),
        })
        .collect();
    Ok(json!({
        "instance": c.instance,
        "dof": c.dof,
        "sample_version": c.sample_version,
        "build": c.build,
        "iceoryx2": {
            "service_type": "ipc",
            "global.root_path": c.root_path,
            "global.prefix": c.prefix,
        },
        "services": services,
    }))
}
