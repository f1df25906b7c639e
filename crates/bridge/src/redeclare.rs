//! When a subscription that hears nothing is declared again (docs/multihost.md, "A lost
//! declaration"). Zenoh retransmits nothing over UDP, its declarations neither: a subscriber's
//! declaration lost on the link leaves the peer routing nothing to it for the rest of the
//! session, while the session itself, its keep-alives and the peer's liveliness token live on.
//! The forwarding thread asks [`Redeclare::due`] where it found nothing to receive, and declares
//! its subscriber again when told to.

/// The silence clock of one subscription: times are CLOCK_MONOTONIC [ns].
#[derive(Debug)]
pub struct Redeclare {
    /// The first silence that counts [ns].
    after_ns: u64,
    /// When the silence began: the last sample, (re)declaration, or moment from which the
    /// peer was expected to send (whichever is latest).
    since: u64,
    /// Declarations again since the last sample: each one doubles the next wait.
    tries: u32,
}

impl Redeclare {
    /// The wait doubles per fruitless try up to this many times the first (a peer that is there
    /// but sends nothing for hours costs a declaration and a log line every `after · 2^4`).
    const MAX_DOUBLINGS: u32 = 4;

    pub fn new(after_ns: u64, now: u64) -> Self {
        Self {
            after_ns,
            since: now,
            tries: 0,
        }
    }

    /// A sample arrived: the subscription works.
    pub fn heard(&mut self, now: u64) {
        self.since = now;
        self.tries = 0;
    }

    /// Nothing is expected now (no peer, or the peer has nothing to answer): a silence starts
    /// counting only from when something is.
    pub fn idle(&mut self, now: u64) {
        self.heard(now);
    }

    /// Where nothing was received: with a sample `expected` (the peer is there and has
    /// something to send), [`due`](Self::due); otherwise [`idle`](Self::idle) and None. The
    /// one rule both forwarding loops apply.
    pub fn silent(&mut self, expected: bool, now: u64) -> Option<u64> {
        if expected {
            self.due(now)
        } else {
            self.idle(now);
            None
        }
    }

    /// When the current silence began.
    pub fn since(&self) -> u64 {
        self.since
    }

    /// The silence [ns] if the subscription has been silent long enough, while something was
    /// expected, to declare it again now; then the next silence is counted from now and lasts
    /// twice as long.
    pub fn due(&mut self, now: u64) -> Option<u64> {
        let wait = self
            .after_ns
            .saturating_mul(1 << self.tries.min(Self::MAX_DOUBLINGS));
        let silent = now.saturating_sub(self.since);
        if silent < wait {
            return None;
        }
        self.since = now;
        self.tries = self.tries.saturating_add(1);
        Some(silent)
    }

    /// Declarations again since the last sample.
    #[cfg(test)]
    pub fn tries(&self) -> u32 {
        self.tries
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    const S: u64 = 1_000_000_000;

    #[test]
    fn due_after_the_silence_then_backs_off_up_to_sixteen_times() {
        let mut r = Redeclare::new(2 * S, 0);
        assert_eq!(r.due(2 * S - 1), None);
        assert_eq!(r.due(2 * S), Some(2 * S));
        assert_eq!(r.tries(), 1);
        // Next after 4 s, 8 s, 16 s, then 32 s each (2 s · 2^4), never more often.
        let mut t = 2 * S;
        for wait in [4, 8, 16, 32, 32, 32] {
            assert_eq!(r.due(t + wait * S - 1), None, "before {wait} s");
            assert_eq!(r.due(t + wait * S), Some(wait * S), "at {wait} s");
            t += wait * S;
        }
    }

    #[test]
    fn a_sample_or_an_idle_spell_restarts_the_clock_and_the_backoff() {
        let mut r = Redeclare::new(2 * S, 0);
        assert!(r.due(2 * S).is_some());
        r.heard(3 * S);
        assert_eq!(r.tries(), 0);
        assert_eq!(r.due(5 * S - 1), None);
        assert_eq!(r.due(5 * S), Some(2 * S));
        assert_eq!(r.silent(false, 6 * S), None);
        assert_eq!((r.tries(), r.since()), (0, 6 * S));
        assert_eq!(r.due(8 * S - 1), None);
        assert_eq!(r.due(8 * S), Some(2 * S));
    }

    #[test]
    fn a_clock_that_goes_back_or_a_huge_bound_never_fires_early() {
        let mut r = Redeclare::new(u64::MAX, 10 * S);
        assert_eq!(r.due(5 * S), None);
        assert_eq!(r.due(u64::MAX - 1), None);
        let mut r = Redeclare::new(2 * S, 10 * S);
        assert_eq!(r.due(0), None);
    }
}
