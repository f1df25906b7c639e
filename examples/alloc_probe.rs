//! Shows where iceoryx2 0.10 allocates on the publish path, and that the loop pool absorbs it:
//! `cargo run --release --example alloc_probe`.
use fuzzyloop_rt::{allocation_count, arm_pool, pool_allocation_count, CountingAllocator};
use iceoryx2::prelude::*;
#[global_allocator]
static A: CountingAllocator = CountingAllocator;
fn main() -> Result<(), Box<dyn std::error::Error>> {
    let node = NodeBuilder::new().create::<ipc::Service>()?;
    let svc = node
        .service_builder(&"fuzzyloop-probe/x".try_into()?)
        .publish_subscribe::<[f64; 8]>()
        .open_or_create()?;
    let p = svc.publisher_builder().create()?;
    let s = svc.subscriber_builder().create()?;
    let ev = node
        .service_builder(&"fuzzyloop-probe/e".try_into()?)
        .event()
        .open_or_create()?;
    let n = ev.notifier_builder().create()?;
    let l = ev.listener_builder().create()?;
    for round in 0..6 {
        if round == 3 {
            arm_pool();
            println!("-- pool armed --");
        }
        let a = (allocation_count(), pool_allocation_count());
        p.loan_uninit()?.write_payload([0.0; 8]).send()?;
        let b = (allocation_count(), pool_allocation_count());
        n.notify()?;
        let _ = l.try_wait(|_| {});
        let _ = s.receive()?;
        let c = (allocation_count(), pool_allocation_count());
        println!(
            "publish: {} system / {} pool allocations; notify+wait+receive: {} system",
            b.0 - a.0,
            b.1 - a.1,
            c.0 - b.0
        );
    }
    Ok(())
}
