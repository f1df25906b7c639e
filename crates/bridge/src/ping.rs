//! The accounting of `--side ping`, Zenoh's own round trip for the benchmark
//! (docs/multihost.md "Benchmark"). Each ping carries its number in its first 8 bytes and
//! the pong echoes them back, so an echo is matched to its own ping only. Without the
//! number, the echo of a ping that had timed out (held by a TCP retransmission: with one
//! segment in flight Linux's loss probe waits ≥ 200 ms, over the ping's 100 ms) was taken
//! for the next ping's, and the one after it arrived while the next was already waiting:
//! from then on every ping "received" its predecessor's echo within ~10 µs of its put.

/// Bytes of the ping's number at the start of both payloads (little-endian u64).
pub const SEQ_LEN: usize = 8;

/// Writes `seq` into the first [`SEQ_LEN`] bytes of `payload` (which is longer).
pub fn stamp(payload: &mut [u8], seq: u64) {
    payload[..SEQ_LEN].copy_from_slice(&seq.to_le_bytes());
}

/// The ping's number in a payload; None if it is too short to carry one.
pub fn seq_of(payload: &[u8]) -> Option<u64> {
    let b: [u8; SEQ_LEN] = payload.get(..SEQ_LEN)?.try_into().ok()?;
    Some(u64::from_le_bytes(b))
}

/// What the pinger knows: the ping it waits for and the counts of everything else.
#[derive(Debug, Default)]
pub struct Book {
    /// The ping awaited: its number and when it was put [ns].
    awaiting: Option<(u64, u64)>,
    /// Pings whose echo did not come within the timeout.
    pub lost: u64,
    /// Echoes of an earlier ping, after its timeout (each also counted in `lost`).
    pub late: u64,
    /// Echoes that answer no ping sent: no number, or one not sent yet.
    pub unexpected: u64,
}

impl Book {
    /// Ping `seq` was put at `at_ns`.
    pub fn sent(&mut self, seq: u64, at_ns: u64) {
        self.awaiting = Some((seq, at_ns));
    }

    /// Whether an echo is still awaited.
    pub fn waiting(&self) -> bool {
        self.awaiting.is_some()
    }

    /// An echo carrying `seq` arrived at `at_ns`: the round trip [ns] if it answers the ping
    /// awaited; anything else is counted (`late`, `unexpected`) and is no round trip.
    pub fn echo(&mut self, seq: Option<u64>, at_ns: u64) -> Option<u64> {
        match (self.awaiting, seq) {
            (Some((want, sent)), Some(s)) if s == want => {
                self.awaiting = None;
                Some(at_ns.saturating_sub(sent))
            }
            (Some((want, _)), Some(s)) if s < want => {
                self.late += 1;
                None
            }
            (None, Some(_)) => {
                // Between pings only an echo of an earlier one can come (its ping timed out
                // or was answered already: a duplicate).
                self.late += 1;
                None
            }
            _ => {
                self.unexpected += 1;
                None
            }
        }
    }

    /// The awaited echo did not come in time.
    pub fn timed_out(&mut self) {
        if self.awaiting.take().is_some() {
            self.lost += 1;
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    const MS: u64 = 1_000_000;

    #[test]
    fn the_number_round_trips_through_a_payload() {
        let mut p = vec![0u8; 40];
        stamp(&mut p, 0x0102_0304_0506_0708);
        assert_eq!(seq_of(&p), Some(0x0102_0304_0506_0708));
        assert_eq!(seq_of(&p[..7]), None);
    }

    /// The 1 % loss case of bench multihost (docs/results, the 10.0 µs "round trip"): ping 1
    /// is lost, its retransmission comes after the 100 ms timeout, so its echo arrives while
    /// ping 2 waits, and ping 2's own echo arrives just after; then ping 3's wait begins with
    /// ping 2's echo possibly still on its way.
    #[test]
    fn a_late_echo_is_not_the_round_trip_of_a_later_ping() {
        let mut b = Book::default();
        b.sent(0, 0);
        assert_eq!(b.echo(Some(0), 200_000), Some(200_000));
        b.sent(1, MS);
        b.timed_out();
        b.sent(2, 101 * MS);
        // Echo 1 (held by the retransmission) is not ping 2's round trip ...
        assert_eq!(b.echo(Some(1), 301 * MS), None);
        // ... its own echo, right behind, is.
        assert_eq!(b.echo(Some(2), 301 * MS + 20_000), Some(200 * MS + 20_000));
        // A duplicate between pings is late too, and ping 3 is answered by its own echo.
        assert_eq!(b.echo(Some(2), 301 * MS + 30_000), None);
        b.sent(3, 302 * MS);
        assert_eq!(b.echo(Some(2), 302 * MS + 10_000), None);
        assert_eq!(b.echo(Some(3), 302 * MS + 200_000), Some(200_000));
        assert_eq!((b.lost, b.late, b.unexpected), (1, 3, 0));
        // No number, or one not sent: counted, never a round trip.
        b.sent(4, 303 * MS);
        assert_eq!(b.echo(None, 303 * MS + 1), None);
        assert_eq!(b.echo(Some(9), 303 * MS + 2), None);
        assert_eq!(b.unexpected, 2);
        assert!(b.waiting());
        b.timed_out();
        b.timed_out();
        assert_eq!(b.lost, 2, "one loss per ping, not per timeout");
    }
}
