//! Unit tests of the crate, against real iceoryx2 services in private temporary domains.

use crate::*;
use fuzzyloop_samples::{CommandSample, StateSample};
use std::os::unix::fs::PermissionsExt;
use std::path::PathBuf;
use std::time::Duration;

/// A fresh domain root of this user (mode 0700), removed on drop.
struct TempRoot(PathBuf);

impl TempRoot {
    fn new(tag: &str) -> Self {
        let root =
            std::env::temp_dir().join(format!("fuzzyloop-ipc-unit-{tag}-{}", std::process::id()));
        let _ = std::fs::remove_dir_all(&root);
        std::fs::create_dir_all(&root).expect("temp root");
        std::fs::set_permissions(&root, std::fs::Permissions::from_mode(0o700)).expect("chmod");
        Self(root)
    }
    fn instance(&self, name: &str) -> Instance {
        Instance::in_domain(name, Domain::at(&self.0).expect("domain")).expect("instance")
    }
}

impl Drop for TempRoot {
    fn drop(&mut self) {
        let _ = std::fs::remove_dir_all(&self.0);
    }
}

/// A controller's and a plant's ports and their nodes on a fresh instance `name`.
fn plant_and_controller<const N: usize>(
    root: &TempRoot,
    name: &str,
) -> (
    ControllerPorts<N>,
    RoleNode,
    PlantPorts<N>,
    RoleNode,
    Instance,
) {
    let inst = root.instance(name);
    let pnode = inst.node(Role::Plant).expect("plant node");
    let plant = inst.plant_ports::<N>(&pnode, 16).expect("plant ports");
    let cnode = inst.node(Role::Controller).expect("controller node");
    let ctrl = inst
        .controller_ports::<N>(&cnode, 16)
        .expect("controller ports");
    (ctrl, cnode, plant, pnode, inst)
}

#[test]
fn the_stream_buffer_has_a_floor() {
    assert_eq!(qos::stream_buffer(0), qos::MIN_STREAM_BUFFER);
    assert_eq!(
        qos::stream_buffer(qos::MIN_STREAM_BUFFER + 1),
        qos::MIN_STREAM_BUFFER + 1
    );
}

#[test]
fn instance_names_are_checked() {
    let root = TempRoot::new("names");
    let d = Domain::at(&root.0).expect("domain");
    for ok in ["a", "loop-1_B", &"x".repeat(64)] {
        assert!(Instance::in_domain(ok, d.clone()).is_ok(), "{ok:?}");
    }
    for bad in ["", "a/b", "a.b", "ä", &"x".repeat(65)] {
        let e = Instance::in_domain(bad, d.clone()).expect_err(bad);
        assert_eq!(e, InstanceError::InvalidName(bad.to_string()));
        assert!(e.to_string().contains("[A-Za-z0-9_-]"), "{e}");
    }
}

#[test]
fn two_domains_never_share_a_prefix() {
    let (a, b) = (TempRoot::new("prefix-a"), TempRoot::new("prefix-b"));
    let (da, db) = (Domain::at(&a.0).expect("a"), Domain::at(&b.0).expect("b"));
    assert_ne!(da.prefix(), db.prefix());
    // Stable: the same root gives the same prefix in every process.
    assert_eq!(da.prefix(), Domain::at(&a.0).expect("a again").prefix());
    let uid = da.owner_uid().expect("owner");
    assert!(
        da.prefix().starts_with(&format!("fl{uid}x")),
        "{}",
        da.prefix()
    );
}

#[test]
fn an_unsafe_domain_root_is_refused_naming_it() {
    let root = TempRoot::new("unsafe");
    std::fs::set_permissions(&root.0, std::fs::Permissions::from_mode(0o777)).expect("chmod");
    let e = Domain::prepare(&root.0).expect_err("world-writable");
    assert!(e.reason.contains("writable by every user"), "{e}");
    assert_eq!(e.path, root.0.display().to_string());

    let link = root.0.with_extension("link");
    let _ = std::fs::remove_file(&link);
    std::os::unix::fs::symlink(&root.0, &link).expect("symlink");
    let e = Domain::prepare(&link).expect_err("symlink");
    let _ = std::fs::remove_file(&link);
    assert!(e.reason.contains("symlink"), "{e}");
}

#[test]
fn a_role_is_taken_once() {
    let root = TempRoot::new("lock");
    let inst = root.instance("locked");
    let node = inst.node(Role::Plant).expect("first plant");
    assert_eq!(inst.running(Role::Plant), Some(std::process::id() as i32));
    match inst.node(Role::Plant) {
        Err(NodeError::Lock(LockError::AlreadyRunning {
            instance,
            role,
            pid,
        })) => {
            assert_eq!((instance.as_str(), role), ("locked", "plant"));
            assert_eq!(pid, Some(std::process::id() as i32));
        }
        Err(e) => panic!("another error: {e}"),
        Ok(_) => panic!("a second plant node was made"),
    }
    drop(node);
    assert_eq!(inst.running(Role::Plant), None);
    assert!(inst.node(Role::Plant).is_ok(), "the lock is free again");
}

#[test]
fn a_state_and_a_command_go_round_between_the_roles_ports() {
    let root = TempRoot::new("ports");
    let (ctrl, _cnode, plant, _pnode, inst) = plant_and_controller::<2>(&root, "ports");
    let lnode = inst.node(Role::Logger).expect("logger node");
    let logger = inst.logger_ports::<2>(&lnode, 16).expect("logger ports");
    plant.connect_peers();
    assert_eq!(
        (ctrl.state_publishers(), plant.command_publishers()),
        (1, 1)
    );

    let mut s = StateSample::<2>::zeroed(7);
    s.position = [0.25, -0.5];
    plant.publish_state(s).expect("publish state");
    assert!(
        ctrl.wait_state_event(Duration::from_millis(100)),
        "the state event woke it"
    );
    let (got, from) = ctrl.try_receive_state().expect("receive").expect("a state");
    assert_eq!(got, s);
    assert_eq!(
        ctrl.try_receive_state().expect("receive"),
        None,
        "one state sent"
    );
    let (logged, lfrom) = logger
        .try_receive_state()
        .expect("receive")
        .expect("logged state");
    assert_eq!((logged, lfrom), (s, from));

    let mut c = CommandSample::<2>::zeroed(7);
    c.command = [1.0, -2.0];
    ctrl.publish_command(c).expect("publish command");
    assert!(
        plant.wait_command_event(Duration::from_millis(100)),
        "the command event woke it"
    );
    let (got, cfrom) = plant
        .try_receive_command()
        .expect("receive")
        .expect("a command");
    assert_eq!(got, c);
    assert_ne!(
        cfrom, from,
        "the command's sender is the controller, not the plant"
    );
}

#[test]
fn another_n_is_refused_naming_both() {
    let root = TempRoot::new("dof");
    let inst = root.instance("dof");
    let pnode = inst.node(Role::Plant).expect("plant node");
    let _plant = inst.plant_ports::<1>(&pnode, 16).expect("plant ports");
    let cnode = inst.node(Role::Controller).expect("controller node");
    match inst.controller_ports::<2>(&cnode, 16) {
        Err(e @ PortsError::DimensionMismatch { .. }) => {
            let text = e.to_string();
            assert!(text.contains("n = 1") && text.contains("n = 2"), "{text}");
        }
        Err(e) => panic!("another error: {e}"),
        Ok(_) => panic!("a controller for n = 2 joined a plant for n = 1"),
    }
}

#[test]
fn the_loop_errors_are_copy_and_say_where() {
    fn copy<T: Copy + std::error::Error>() {}
    copy::<SendError>();
    copy::<ReceiveError>();
    copy::<LoopIoError>();
    let e = LoopIoError::from(SendError::Notify {
        service: "state-event",
        cause: iceoryx2::port::notifier::NotifierNotifyError::MissedDeadline,
    });
    assert!(e.to_string().contains("state-event"), "{e}");
}

#[test]
fn the_contract_lists_every_service_of_the_instance() {
    let root = TempRoot::new("contract");
    let inst = root.instance("wire");
    let c = inst.contract::<2>(100);
    let names: Vec<&str> = c.services.iter().map(|s| s.what).collect();
    assert_eq!(
        names,
        [
            service::STATE,
            service::COMMAND,
            service::STATUS,
            service::STATE_EVENT,
            service::COMMAND_EVENT
        ]
    );
    assert!(c
        .services
        .iter()
        .all(|s| s.name == format!("fuzzyloop/wire/{}", s.what)));
    assert_eq!(c.services[0].size, core::mem::size_of::<StateSample<2>>());
    assert_eq!(c.services[0].subscriber_max_buffer_size, 100);
    assert_eq!(c.prefix, inst.domain().prefix());
}

/// Loans ahead (`preloan_state`, `preloan_command`): a sample loaned before it is due is the
/// one sent, each publish sends exactly one sample whether a loan was held or not, loaning
/// twice holds one loan (iceoryx2's default allows two per publisher: a second held loan
/// would leave no room for a send's own), and the loan held at the end is returned when the
/// ports drop.
#[test]
fn samples_loaned_ahead_are_sent_once_each() {
    let root = TempRoot::new("preloan");
    let (ctrl, _cnode, plant, pnode, inst) = plant_and_controller::<1>(&root, "preloan");
    plant.connect_peers();
    for k in 0..40u64 {
        // Every way: no loan, one loan, a loan asked for twice.
        for _ in 0..(k % 3) {
            plant.preloan_state();
            ctrl.preloan_command();
        }
        let mut s = StateSample::<1>::zeroed(k);
        s.position = [k as f64];
        plant.publish_state_quietly(s).expect("publish state");
        let (got, _) = ctrl.try_receive_state().expect("receive").expect("a state");
        assert_eq!(got, s, "k = {k}");
        assert_eq!(ctrl.try_receive_state().expect("receive"), None, "k = {k}");
        let mut c = CommandSample::<1>::zeroed(k);
        c.command = [0.5 * k as f64];
        ctrl.publish_command(c).expect("publish command");
        let (got, _) = plant
            .try_receive_command()
            .expect("receive")
            .expect("a command");
        assert_eq!(got, c, "k = {k}");
        assert_eq!(plant.try_receive_command().expect("receive"), None);
    }
    // Asked for twice, one loan is held: the publisher can still lend one more (a second held
    // loan would use up iceoryx2's two per publisher).
    plant.preloan_state();
    plant.preloan_state();
    let extra = plant
        .state_publisher
        .loan_uninit()
        .expect("room for one more loan");
    drop(extra);
    // A loan held at the end: dropping the ports returns it (no panic, no leak iceoryx2
    // complains of), and new ports on the same services publish again.
    plant.preloan_state();
    drop(plant);
    let plant = inst
        .plant_ports::<1>(&pnode, 16)
        .expect("plant ports again");
    plant.connect_peers();
    plant
        .publish_state_quietly(StateSample::<1>::zeroed(99))
        .expect("publish after the drop");
}
