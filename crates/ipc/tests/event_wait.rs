//! An event wait shorter than 1 µs returns (issue 25, item 5): iceoryx2 0.10 turns it into a
//! zero `SO_RCVTIMEO`, which the kernel reads as "no timeout", and the plant, woken within
//! 1 µs of its deadline, blocked until the next command; a controller restarted meanwhile
//! waited for a state that never came, and the loop hung for a minute. Real iceoryx2 services
//! in a private domain, no peer: nothing will ever wake the waits.

use fuzzyloop_ipc::{Domain, Instance, Role};
use std::sync::mpsc;
use std::time::Duration;

#[test]
fn sub_microsecond_event_waits_return() {
    let root = std::env::temp_dir().join(format!("fuzzyloop-event-wait-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&root);
    std::fs::create_dir_all(&root).expect("domain root");
    let (tx, rx) = mpsc::channel();
    let r = root.clone();
    // In a thread: the bug blocks for ever, and the test must fail, not hang.
    std::thread::spawn(move || {
        let inst =
            Instance::in_domain("eventwait", Domain::at(&r).expect("domain")).expect("instance");
        let pnode = inst.node(Role::Plant).expect("plant node");
        let plant = inst.plant_ports::<1>(&pnode, 16).expect("plant ports");
        let cnode = inst.node(Role::Controller).expect("controller node");
        let ctrl = inst
            .controller_ports::<1>(&cnode, 16)
            .expect("controller ports");
        for ns in [0, 1, 500, 999] {
            let t = Duration::from_nanos(ns);
            assert!(!plant.wait_command_event(t), "no command event was sent");
            assert!(!ctrl.wait_state_event(t), "no state event was sent");
        }
        tx.send(()).expect("report");
    });
    let done = rx.recv_timeout(Duration::from_secs(20));
    let _ = std::fs::remove_dir_all(&root);
    assert!(
        done.is_ok(),
        "an event wait of < 1 µs did not return within 20 s (a zero SO_RCVTIMEO blocks)"
    );
}
