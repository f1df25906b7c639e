//! What crosses the link and how a received payload is checked before it is published into
//! the local iceoryx2 services. A payload is the sample's bytes exactly as in shared memory
//! (docs/interop.md "Samples": `#[repr(C)]`, no implicit padding, little-endian as the
//! machine), so seq and every timestamp arrive intact. The attachment names the sending
//! bridge: a 4-byte tag and its 16-byte Zenoh session id.

use fuzzyloop_samples::{CommandSample, LoopStatus, StateSample};

/// First bytes of every attachment: "fuzzyloop bridge, attachment format 1".
pub const TAG: [u8; 4] = *b"FLB1";
/// Attachment length: the tag and a Zenoh session id.
pub const ATTACHMENT_LEN: usize = 4 + 16;

/// A sample type that crosses the link as its bytes.
///
/// # Safety
/// `Self` is `#[repr(C)]` of integers and floats only, without implicit padding, so every
/// byte is initialised (reading it as bytes is sound) and every bit pattern is a valid value
/// (building it from untrusted bytes is sound; the checks below then judge the values).
pub unsafe trait Wire: Copy {}

// SAFETY: #[repr(C)] of u32/u64/f64 and arrays of them, no implicit padding
// (tests/wire_contract.rs checks every offset and size).
unsafe impl<const N: usize> Wire for StateSample<N> {}
// SAFETY: as for StateSample.
unsafe impl<const N: usize> Wire for CommandSample<N> {}
// SAFETY: as for StateSample (u64 counters and histograms of u64).
unsafe impl Wire for LoopStatus {}

/// The bytes of `v`, as they sit in shared memory.
pub fn bytes_of<T: Wire>(v: &T) -> &[u8] {
    // SAFETY: `Wire` guarantees every byte of T is initialised; the slice borrows `v`.
    unsafe { core::slice::from_raw_parts((v as *const T).cast::<u8>(), size_of::<T>()) }
}

/// A `T` from exactly `size_of::<T>()` bytes; None for any other length.
pub fn from_bytes<T: Wire>(b: &[u8]) -> Option<T> {
    if b.len() != size_of::<T>() {
        return None;
    }
    // SAFETY: the length is checked, `Wire` makes every bit pattern a valid T, and
    // read_unaligned needs no alignment of the network buffer.
    Some(unsafe { core::ptr::read_unaligned(b.as_ptr().cast::<T>()) })
}

/// The attachment of this bridge's puts.
pub fn attachment(zid: [u8; 16]) -> [u8; ATTACHMENT_LEN] {
    let mut a = [0u8; ATTACHMENT_LEN];
    a[..4].copy_from_slice(&TAG);
    a[4..].copy_from_slice(&zid);
    a
}

/// The sender's session id from an attachment; None if it is not a bridge's.
pub fn sender(attachment: Option<&[u8]>) -> Option<[u8; 16]> {
    let a = attachment?;
    if a.len() != ATTACHMENT_LEN || a[..4] != TAG {
        return None;
    }
    let mut id = [0u8; 16];
    id.copy_from_slice(&a[4..]);
    Some(id)
}

/// Why a received payload was not published into iceoryx2 (each is counted).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Refusal {
    /// Another key expression than the stream's (a wildcard put), or a delete.
    Key,
    /// No bridge attachment, or one of the wrong shape.
    Attachment,
    /// A sender outside `--allow-peer`.
    NotAllowed,
    /// Another sender than the bound bridge, while that one is alive.
    Foreign,
    /// Not the size of the sample type.
    Size,
    /// Another sample version or n.
    Header,
    /// seq not after the last one forwarded (a replay or a duplicate), or a command for a
    /// state that was never sent.
    Seq,
    /// Crossed the link too late to be of use: a command for a period the plant has already
    /// closed (it published a newer state: the deadline passed), or a state whose period's
    /// deadline passed before it arrived (a newer state is already in hand, or, with one clock,
    /// its next tick is past). Each is a period the plant counted as a miss.
    Stale,
    /// A value that must be finite is not.
    NonFinite,
}

/// Refusal counters of one stream.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub struct Refused {
    /// See [`Refusal::Key`].
    pub key: u64,
    /// See [`Refusal::Attachment`].
    pub attachment: u64,
    /// See [`Refusal::NotAllowed`].
    pub not_allowed: u64,
    /// See [`Refusal::Foreign`].
    pub foreign: u64,
    /// See [`Refusal::Size`].
    pub size: u64,
    /// See [`Refusal::Header`].
    pub header: u64,
    /// See [`Refusal::Seq`].
    pub seq: u64,
    /// See [`Refusal::Stale`].
    pub stale: u64,
    /// See [`Refusal::NonFinite`].
    pub non_finite: u64,
}

impl Refused {
    /// Count `r`.
    pub fn count(&mut self, r: Refusal) {
        let c = match r {
            Refusal::Key => &mut self.key,
            Refusal::Attachment => &mut self.attachment,
            Refusal::NotAllowed => &mut self.not_allowed,
            Refusal::Foreign => &mut self.foreign,
            Refusal::Size => &mut self.size,
            Refusal::Header => &mut self.header,
            Refusal::Seq => &mut self.seq,
            Refusal::Stale => &mut self.stale,
            Refusal::NonFinite => &mut self.non_finite,
        };
        *c += 1;
    }

    /// All refusals.
    pub fn total(&self) -> u64 {
        self.key
            + self.attachment
            + self.not_allowed
            + self.foreign
            + self.size
            + self.header
            + self.seq
            + self.stale
            + self.non_finite
    }

    /// As a JSON object.
    pub fn to_json(self) -> serde_json::Value {
        serde_json::json!({
            "key": self.key,
            "attachment": self.attachment,
            "not_allowed": self.not_allowed,
            "foreign": self.foreign,
            "size": self.size,
            "header": self.header,
            "seq": self.seq,
            "stale": self.stale,
            "non_finite": self.non_finite,
            "total": self.total(),
        })
    }
}

/// The binding rule of the loop's own peers, applied to remote bridges: take the first
/// sender whose sample passes the checks and refuse any other, until the bound one has been
/// silent `rebind_after_ns` (`rt.watchdog_periods` periods) *and* the peer bridge's
/// liveliness token was lost since it was bound (`epoch`, the count of such losses, moved):
/// then take the next (a restarted bridge has a new session id). Silence alone is not
/// enough: a loaded controller is often silent for a few periods, and a foreign peer
/// answering every state would take the binding in that gap.
#[derive(Debug)]
pub struct Binding {
    bound: Option<([u8; 16], u64, u64)>,
    allow: Vec<[u8; 16]>,
    rebind_after_ns: u64,
}

impl Binding {
    /// Bind to nobody yet; `allow` empty admits any sender.
    pub fn new(allow: Vec<[u8; 16]>, rebind_after_ns: u64) -> Self {
        Self {
            bound: None,
            allow,
            rebind_after_ns,
        }
    }

    /// Whether a sample of `from` at `now_ns` may be considered (then call [`Binding::take`]
    /// once it has passed its own checks).
    pub fn admit(&self, from: [u8; 16], now_ns: u64, epoch: u64) -> Result<(), Refusal> {
        if !self.allow.is_empty() && !self.allow.contains(&from) {
            return Err(Refusal::NotAllowed);
        }
        match self.bound {
            Some((b, _, _)) if b == from => Ok(()),
            Some((_, last, e))
                if now_ns.saturating_sub(last) < self.rebind_after_ns || e == epoch =>
            {
                Err(Refusal::Foreign)
            }
            _ => Ok(()),
        }
    }

    /// The bound sender, if any.
    pub fn bound(&self) -> Option<[u8; 16]> {
        self.bound.map(|(b, _, _)| b)
    }

    /// `from` sent a valid sample at `now_ns`: (re)bind to it. True if this is a new binding.
    pub fn take(&mut self, from: [u8; 16], now_ns: u64, epoch: u64) -> bool {
        let new = self.bound() != Some(from);
        self.bound = Some((from, now_ns, epoch));
        new
    }
}

fn finite(v: &[f64]) -> bool {
    v.iter().all(|x| x.is_finite())
}

/// Checks of a state from the link. `last_seq` is the last forwarded state's seq (None before
/// the first); a seq of 0 is a restarted plant and is taken.
pub fn check_state<const N: usize>(
    s: &StateSample<N>,
    last_seq: Option<u64>,
) -> Result<(), Refusal> {
    s.header.check::<N>().map_err(|_| Refusal::Header)?;
    if let Some(l) = last_seq {
        if s.header.seq <= l && s.header.seq != 0 {
            return Err(Refusal::Seq);
        }
    }
    // The plant never publishes a non-finite state (it refuses a non-finite step and keeps
    // the last state): one from the link is forged or corrupt.
    if !(finite(&s.position)
        && finite(&s.velocity)
        && finite(&s.friction)
        && finite(&s.applied_command)
        && finite(&s.true_position)
        && finite(&s.true_velocity))
    {
        return Err(Refusal::NonFinite);
    }
    Ok(())
}

/// Checks of a command from the link: its seq answers a state this bridge forwarded
/// (`newest_state` is the newest one's seq) and is after the last command forwarded; u and
/// the reference are finite. Lateness is [`stale_command`]'s.
pub fn check_command<const N: usize>(
    c: &CommandSample<N>,
    newest_state: Option<u64>,
    last_seq: Option<u64>,
) -> Result<(), Refusal> {
    c.header.check::<N>().map_err(|_| Refusal::Header)?;
    let seq = c.header.seq;
    let Some(newest) = newest_state.filter(|&n| seq <= n) else {
        return Err(Refusal::Seq);
    };
    // A replay or duplicate, unless the plant restarted (its states went back below it).
    if last_seq.is_some_and(|l| seq <= l && newest >= l) {
        return Err(Refusal::Seq);
    }
    if !(finite(&c.command) && finite(&c.desired_position) && finite(&c.desired_velocity)) {
        return Err(Refusal::NonFinite);
    }
    Ok(())
}

/// A command (that passed [`check_command`]) for an older state than the newest forwarded is
/// stale: the plant published that newer state only after closing the command's period, so
/// it could only count it as late. It is refused (`Refusal::Stale`, counted) and the plant
/// never sees it; its deadline logic is unchanged: the period was already its miss.
pub fn stale_command<const N: usize>(c: &CommandSample<N>, newest_state: Option<u64>) -> bool {
    newest_state.is_some_and(|n| c.header.seq < n)
}

/// Checks of a status from the link.
pub fn check_status<const N: usize>(s: &LoopStatus, last_seq: Option<u64>) -> Result<(), Refusal> {
    // The status header carries the plant's n and the sample version.
    s.header.check::<N>().map_err(|_| Refusal::Header)?;
    if last_seq.is_some_and(|l| s.header.seq <= l && s.header.seq != 0) {
        return Err(Refusal::Seq);
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn bytes_round_trip_and_sizes_are_checked() {
        let mut s = StateSample::<2>::zeroed(7);
        s.header.t_publish_ns = 123;
        s.position = [1.0, -2.0];
        let b = bytes_of(&s).to_vec();
        assert_eq!(b.len(), 64 + 48 * 2);
        let back: StateSample<2> = from_bytes(&b).expect("same size");
        assert_eq!(back, s);
        assert!(from_bytes::<StateSample<2>>(&b[1..]).is_none());
        assert!(from_bytes::<StateSample<1>>(&b).is_none());
    }

    #[test]
    fn states_are_refused_for_header_seq_and_nan() {
        let mut s = StateSample::<1>::zeroed(5);
        assert_eq!(check_state(&s, Some(4)), Ok(()));
        assert_eq!(check_state(&s, Some(5)), Err(Refusal::Seq));
        s.position[0] = f64::NAN;
        assert_eq!(check_state(&s, Some(4)), Err(Refusal::NonFinite));
        s.position[0] = 0.0;
        s.header.dof = 2;
        assert_eq!(check_state(&s, None), Err(Refusal::Header));
    }

    #[test]
    fn commands_must_answer_a_sent_state() {
        let mut c = CommandSample::<1>::zeroed(9);
        assert_eq!(check_command(&c, Some(8), None), Err(Refusal::Seq));
        assert_eq!(check_command(&c, Some(9), Some(8)), Ok(()));
        assert_eq!(check_command(&c, Some(10), Some(9)), Err(Refusal::Seq));
        // The plant has moved on to period 10: the command for 9 came too late.
        assert_eq!(check_command(&c, Some(10), Some(8)), Ok(()));
        assert!(stale_command(&c, Some(10)));
        assert!(!stale_command(&c, Some(9)));
        c.command[0] = f64::INFINITY;
        assert_eq!(check_command(&c, Some(9), None), Err(Refusal::NonFinite));
    }

    #[test]
    fn a_second_sender_is_refused_while_the_first_is_alive() {
        let (a, b) = ([1u8; 16], [2u8; 16]);
        let mut bind = Binding::new(Vec::new(), 10);
        assert_eq!(bind.admit(a, 0, 0), Ok(()));
        assert!(bind.take(a, 0, 0));
        assert_eq!(bind.admit(b, 5, 0), Err(Refusal::Foreign));
        // Silent, but its bridge's token never went: still bound.
        assert_eq!(bind.admit(b, 11, 0), Err(Refusal::Foreign));
        // The token went (epoch 1) and a while ago it was heard: a restarted bridge may bind.
        assert_eq!(bind.admit(b, 5, 1), Err(Refusal::Foreign));
        assert_eq!(bind.admit(b, 11, 1), Ok(()));
        let only_b = Binding::new(vec![b], 10);
        assert_eq!(only_b.admit(a, 0, 0), Err(Refusal::NotAllowed));
        assert_eq!(sender(Some(&attachment(a))), Some(a));
        assert_eq!(sender(Some(b"FLB0xxxxxxxxxxxxxxxx")), None);
    }
}
