//! The ports of each role and the loop's send and receive calls: the real-time path. Its
//! errors ([`SendError`], [`ReceiveError`]) are `Copy` and carry iceoryx2's own `Copy` causes,
//! so a failed send formats nothing and allocates nothing in the loop; the text is made only
//! when someone displays it, outside the loop.

use crate::error::{ReceiveError, SendError};
use crate::{SenderId, Svc};
use fuzzyloop_samples::{CommandSample, LoopStatus, StateSample};
use iceoryx2::port::listener::Listener;
use iceoryx2::port::notifier::Notifier;
use iceoryx2::port::publisher::Publisher;
use iceoryx2::port::subscriber::Subscriber;
use iceoryx2::prelude::*;
use iceoryx2::sample_mut_uninit::SampleMutUninit;
use iceoryx2::service::port_factory::publish_subscribe::PortFactory as PubSubFactory;
use std::fmt::Debug;

fn publish<T: Debug + ZeroCopySend + Copy>(
    p: &Publisher<Svc, T, ()>,
    value: T,
    service: &'static str,
) -> Result<usize, SendError> {
    publish_loaned(p, None, value, service)
}

/// A sample loaned ahead of its send: [`Preloan`].
type Loan<T> = SampleMutUninit<Svc, core::mem::MaybeUninit<T>, ()>;

/// Publish `value` in `loaned`, else in a sample loaned now.
fn publish_loaned<T: Debug + ZeroCopySend + Copy>(
    p: &Publisher<Svc, T, ()>,
    loaned: Option<Loan<T>>,
    value: T,
    service: &'static str,
) -> Result<usize, SendError> {
    let sample = match loaned {
        Some(s) => s,
        None => p
            .loan_uninit()
            .map_err(|cause| SendError::Loan { service, cause })?,
    };
    sample
        .write_payload(value)
        .send()
        .map_err(|cause| SendError::Send { service, cause })
}

/// The next sample of a stream, loaned before it is due (issue 25 item 2): the loan walks the
/// publisher's pool and the chunk's memory, which a side waking from a 1 ms sleep finds cold;
/// loaned while the side has time (before its sleep, or while it waits for the peer), only the
/// write and the send stay on the hand-over. One sample is held at a time (iceoryx2's
/// default allows two loans per publisher). A loan that fails here is left to the send, which
/// loans again and reports the error. Public for `bench jitter`'s floors, which loan as the loop
/// does.
pub struct Preloan<T: Debug + ZeroCopySend + Copy + 'static>(core::cell::Cell<Option<Loan<T>>>);

impl<T: Debug + ZeroCopySend + Copy + 'static> Default for Preloan<T> {
    fn default() -> Self {
        Self(core::cell::Cell::new(None))
    }
}

impl<T: Debug + ZeroCopySend + Copy + 'static> Preloan<T> {
    /// Nothing loaned yet.
    pub fn new() -> Self {
        Self::default()
    }

    /// Loan the next sample of `p` now, unless one is held.
    pub fn fill(&self, p: &Publisher<Svc, T, ()>) {
        let held = self.0.take();
        self.0.set(held.or_else(|| p.loan_uninit().ok()));
    }

    /// Publish `value` in the held sample, or in one loaned now; the number of subscribers
    /// it reached.
    pub fn publish(
        &self,
        p: &Publisher<Svc, T, ()>,
        value: T,
        service: &'static str,
    ) -> Result<usize, SendError> {
        publish_loaned(p, self.0.take(), value, service)
    }
}

fn notify(n: &Notifier<Svc>, service: &'static str) -> Result<(), SendError> {
    n.notify()
        .map(|_| ())
        .map_err(|cause| SendError::Notify { service, cause })
}

fn receive<T: Debug + ZeroCopySend + Copy>(
    s: &Subscriber<Svc, T, ()>,
    service: &'static str,
) -> Result<Option<(T, SenderId)>, ReceiveError> {
    match s.receive() {
        Ok(Some(sample)) => Ok(Some((*sample, SenderId(sample.origin().value())))),
        Ok(None) => Ok(None),
        Err(cause) => Err(ReceiveError { service, cause }),
    }
}

/// Block until `listener` has an event or `timeout` passed, then take its events; true if
/// there were any. The timeout is ppoll's, an hrtimer exact to the ns (no slack for a
/// SCHED_FIFO caller). iceoryx2 0.10's own `timed_wait` sets the socket's `SO_RCVTIMEO`,
/// which the kernel counts in jiffies: a plant waiting for a command until its deadline 1 ms
/// ahead woke 4–10 ms late at HZ = 250 whenever none came, and a timeout under 1 µs was no
/// timeout at all (issue 25, item 5; docs/latency.md). Every event wait of the loop is this
/// one (also `bench ipc`'s, so that its floor is the loop's hand-over).
pub fn wait_event(listener: &Listener<Svc>, timeout: core::time::Duration) -> bool {
    use rustix::event::{poll, PollFd, PollFlags, Timespec};
    // SAFETY: the descriptor belongs to the listener, which outlives this borrow; it is only
    // polled here, never closed or read.
    let fd =
        unsafe { rustix::fd::BorrowedFd::borrow_raw(listener.file_descriptor().native_handle()) };
    let mut fds = [PollFd::new(&fd, PollFlags::IN)];
    let ts = Timespec {
        tv_sec: timeout.as_secs().min(i32::MAX as u64) as _,
        tv_nsec: timeout.subsec_nanos() as _,
    };
    // rustix's poll is ppoll on Linux (a timespec, no signal mask). EINTR or an error is "no
    // event": the caller checks its clock and waits again.
    if !matches!(poll(&mut fds, Some(&ts)), Ok(n) if n > 0) {
        return false;
    }
    let mut woke = false;
    let _ = listener.try_wait(|_| woke = true);
    woke
}

/// Ports of the plant emulator.
pub struct PlantPorts<const N: usize> {
    pub(crate) state_publisher: Publisher<Svc, StateSample<N>, ()>,
    pub(crate) state_notifier: Notifier<Svc>,
    pub(crate) command_subscriber: Subscriber<Svc, CommandSample<N>, ()>,
    pub(crate) command_listener: Listener<Svc>,
    pub(crate) status_publisher: Publisher<Svc, LoopStatus, ()>,
    pub(crate) command_service: PubSubFactory<Svc, CommandSample<N>, ()>,
    pub(crate) next_state: Preloan<StateSample<N>>,
}

impl<const N: usize> PlantPorts<N> {
    /// Publish x_k and wake the controller.
    #[inline]
    pub fn publish_state(&self, s: StateSample<N>) -> Result<(), SendError> {
        self.publish_state_quietly(s)?;
        self.notify_state()
    }

    /// Publish x_k without waking anyone (the spin strategy: the controller is polling).
    #[inline]
    pub fn publish_state_quietly(&self, s: StateSample<N>) -> Result<(), SendError> {
        self.next_state
            .publish(&self.state_publisher, s, "state")
            .map(|_| ())
    }

    /// Loan the next state's sample now (off the hand-over: before the sleep to the tick), so
    /// that its publish only writes and sends.
    #[inline]
    pub fn preloan_state(&self) {
        self.next_state.fill(&self.state_publisher);
    }

    /// Wake the controller's event wait.
    #[inline]
    pub fn notify_state(&self) -> Result<(), SendError> {
        notify(&self.state_notifier, "state-event")
    }

    /// Next queued command, if any.
    #[inline]
    pub fn try_receive_command(
        &self,
    ) -> Result<Option<(CommandSample<N>, SenderId)>, ReceiveError> {
        receive(&self.command_subscriber, "command")
    }

    /// Block until a command event or `timeout`; true if woken by an event.
    #[inline]
    pub fn wait_command_event(&self, timeout: core::time::Duration) -> bool {
        wait_event(&self.command_listener, timeout)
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
    pub fn publish_status(&self, s: LoopStatus) -> Result<(), SendError> {
        publish(&self.status_publisher, s, "status").map(|_| ())
    }
}

/// Ports of the controller.
pub struct ControllerPorts<const N: usize> {
    pub(crate) state_subscriber: Subscriber<Svc, StateSample<N>, ()>,
    pub(crate) state_listener: Listener<Svc>,
    pub(crate) command_publisher: Publisher<Svc, CommandSample<N>, ()>,
    pub(crate) command_notifier: Notifier<Svc>,
    pub(crate) state_service: PubSubFactory<Svc, StateSample<N>, ()>,
    pub(crate) next_command: Preloan<CommandSample<N>>,
}

impl<const N: usize> ControllerPorts<N> {
    /// Block until a state event or `timeout`; true if woken by an event.
    #[inline]
    pub fn wait_state_event(&self, timeout: core::time::Duration) -> bool {
        wait_event(&self.state_listener, timeout)
    }

    /// Next queued state and its sender, if any.
    #[inline]
    pub fn try_receive_state(&self) -> Result<Option<(StateSample<N>, SenderId)>, ReceiveError> {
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
    pub fn publish_command(&self, c: CommandSample<N>) -> Result<(), SendError> {
        self.next_command
            .publish(&self.command_publisher, c, "command")?;
        notify(&self.command_notifier, "command-event")
    }

    /// Loan the next command's sample now (off the hand-over: while waiting for the state),
    /// so that its publish only writes and sends.
    #[inline]
    pub fn preloan_command(&self) {
        self.next_command.fill(&self.command_publisher);
    }

    /// Number of state publishers (the plant is there when ≥ 1).
    pub fn state_publishers(&self) -> usize {
        self.state_service.dynamic_config().number_of_publishers()
    }
}

/// Ports of the logger.
pub struct LoggerPorts<const N: usize> {
    pub(crate) state_subscriber: Subscriber<Svc, StateSample<N>, ()>,
    pub(crate) command_subscriber: Subscriber<Svc, CommandSample<N>, ()>,
    pub(crate) state_service: PubSubFactory<Svc, StateSample<N>, ()>,
}

impl<const N: usize> LoggerPorts<N> {
    /// Next queued state and its sender, if any.
    pub fn try_receive_state(&self) -> Result<Option<(StateSample<N>, SenderId)>, ReceiveError> {
        receive(&self.state_subscriber, "state")
    }

    /// Next queued command and its sender, if any.
    pub fn try_receive_command(
        &self,
    ) -> Result<Option<(CommandSample<N>, SenderId)>, ReceiveError> {
        receive(&self.command_subscriber, "command")
    }

    /// Number of state publishers (the plant is there when ≥ 1).
    pub fn state_publishers(&self) -> usize {
        self.state_service.dynamic_config().number_of_publishers()
    }
}

/// One direction of a bridge (crates/bridge): a subscriber to `state` or `command` and the
/// listener of its event, without the publishers of a role, so that a process can receive
/// one stream on one thread while another thread holds the role's ports. iceoryx2's `ipc`
/// ports are not `Send`: each thread makes its own.
pub struct Tap<T: Debug + ZeroCopySend + Copy + 'static> {
    pub(crate) subscriber: Subscriber<Svc, T, ()>,
    pub(crate) listener: Listener<Svc>,
    pub(crate) what: &'static str,
}

impl<T: Debug + ZeroCopySend + Copy + 'static> Tap<T> {
    /// Block until the stream's event or `timeout`; true if woken by an event.
    pub fn wait(&self, timeout: core::time::Duration) -> bool {
        wait_event(&self.listener, timeout)
    }

    /// Next queued sample and its sender, if any.
    pub fn try_receive(&self) -> Result<Option<(T, SenderId)>, ReceiveError> {
        receive(&self.subscriber, self.what)
    }
}
