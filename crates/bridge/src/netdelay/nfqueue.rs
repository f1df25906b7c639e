//! A netfilter queue (NFQUEUE) client over a netlink socket, just what a delay needs: bind a
//! queue with metadata-only copies, read packet ids, send verdicts, and a descriptor to
//! wait on with a timeout. Written here on rustix's netlink socket because the `nfq` crate's
//! release on crates.io (0.2.5) does not expose its socket, so no timed wait is possible
//! (its repository added that later, unreleased). The message layouts are the kernel's
//! (include/uapi/linux/netfilter/nfnetlink_queue.h): netlink header and attribute fields in
//! host order, the nfnetlink queue's own fields big-endian.

use rustix::fd::{AsFd, BorrowedFd, OwnedFd};
use rustix::io::Errno;
use rustix::net::{netlink, AddressFamily, RecvFlags, SendFlags, SocketType};

const NFNL_SUBSYS_QUEUE: u16 = 3;
const NFQNL_MSG_PACKET: u16 = 0;
const NFQNL_MSG_VERDICT: u16 = 1;
const NFQNL_MSG_CONFIG: u16 = 2;
const NFQA_PACKET_HDR: u16 = 1;
const NFQA_VERDICT_HDR: u16 = 2;
const NFQA_TIMESTAMP: u16 = 4;
const NFQA_CFG_CMD: u16 = 1;
const NFQA_CFG_PARAMS: u16 = 2;
const NFQA_CFG_QUEUE_MAXLEN: u16 = 3;
const NFQNL_CFG_CMD_BIND: u8 = 1;
const NFQNL_COPY_META: u8 = 1;
const NF_ACCEPT: u32 = 1;
const NLM_F_REQUEST: u16 = 1;
const NLM_F_ACK: u16 = 4;
const NLMSG_ERROR: u16 = 2;
const NLMSG_HDRLEN: usize = 16;
const NFGENMSG_LEN: usize = 4;
/// The attribute type without its NLA_F_NESTED / NLA_F_NET_BYTEORDER flags.
const NLA_TYPE_MASK: u16 = 0x3fff;

/// A queue operation that failed.
#[derive(Debug, thiserror::Error)]
pub enum QueueError {
    #[error("cannot open a netfilter netlink socket: {0} (needs root or CAP_NET_ADMIN)")]
    Open(Errno),
    #[error("the kernel refused {what} of NFQUEUE {queue}: {errno} (another process bound it, or no nfnetlink_queue in the kernel)")]
    Config {
        what: &'static str,
        queue: u16,
        errno: Errno,
    },
    #[error("netlink {what}: {errno}")]
    Io { what: &'static str, errno: Errno },
}

/// What one netlink message from the kernel said.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Event {
    /// A packet is held under this id until its verdict. `stamp_ns`: the kernel's time stamp
    /// of the packet (CLOCK_REALTIME, µs resolution) when it has one: only while something
    /// on the machine asked for receive time stamps (SO_TIMESTAMP), see `Queue::open`.
    Packet { id: u32, stamp_ns: Option<u64> },
    /// A request of ours failed (a verdict for an id the kernel no longer holds: its device
    /// went down), or an acknowledgement (errno 0) of request `seq`.
    Ack { seq: u32, errno: i32 },
}

/// One bound queue.
pub struct Queue {
    fd: OwnedFd,
    queue: u16,
    seq: u32,
    /// Receive buffer, allocated once: metadata-only messages are ~100 bytes, many per read.
    buf: Vec<u8>,
}

impl AsFd for Queue {
    fn as_fd(&self) -> BorrowedFd<'_> {
        self.fd.as_fd()
    }
}

/// One request: netlink header, nfgenmsg (the queue number), one attribute. Returns its length.
fn request(
    out: &mut [u8; 64],
    msg: u16,
    flags: u16,
    seq: u32,
    queue: u16,
    attr: u16,
    payload: &[u8],
) -> usize {
    let attr_len = 4 + payload.len();
    let total = NLMSG_HDRLEN + NFGENMSG_LEN + attr_len.next_multiple_of(4);
    out[..total].fill(0);
    out[0..4].copy_from_slice(&(total as u32).to_ne_bytes());
    out[4..6].copy_from_slice(&((NFNL_SUBSYS_QUEUE << 8) | msg).to_ne_bytes());
    out[6..8].copy_from_slice(&flags.to_ne_bytes());
    out[8..12].copy_from_slice(&seq.to_ne_bytes());
    // nfgenmsg: family AF_UNSPEC, version NFNETLINK_V0, res_id = the queue (big-endian).
    out[18..20].copy_from_slice(&queue.to_be_bytes());
    out[20..22].copy_from_slice(&(attr_len as u16).to_ne_bytes());
    out[22..24].copy_from_slice(&attr.to_ne_bytes());
    out[24..24 + payload.len()].copy_from_slice(payload);
    total
}

fn u16_at(b: &[u8], at: usize) -> Option<u16> {
    Some(u16::from_ne_bytes(b.get(at..at + 2)?.try_into().ok()?))
}

fn u32_at(b: &[u8], at: usize) -> Option<u32> {
    Some(u32::from_ne_bytes(b.get(at..at + 4)?.try_into().ok()?))
}

/// A big-endian integer of `n` (4 or 8) bytes at `at`.
fn be_u64(b: &[u8], at: usize, n: usize) -> Option<u64> {
    let f = b.get(at..at + n)?;
    Some(f.iter().fold(0u64, |v, &x| v << 8 | u64::from(x)))
}

/// The events of one datagram from the kernel; a malformed tail is ignored.
pub fn parse(datagram: &[u8], mut on: impl FnMut(Event)) {
    let mut off = 0;
    while let (Some(len), Some(ty)) = (u32_at(datagram, off), u16_at(datagram, off + 4)) {
        let len = len as usize;
        let Some(msg) = datagram.get(off..off + len).filter(|_| len >= NLMSG_HDRLEN) else {
            break;
        };
        if ty == NLMSG_ERROR {
            if let (Some(e), Some(seq)) = (u32_at(msg, NLMSG_HDRLEN), u32_at(msg, 8)) {
                on(Event::Ack {
                    seq,
                    errno: (e as i32).saturating_neg(),
                });
            }
        } else if ty == (NFNL_SUBSYS_QUEUE << 8) | NFQNL_MSG_PACKET {
            let (mut id, mut stamp_ns) = (None, None);
            let mut a = NLMSG_HDRLEN + NFGENMSG_LEN;
            while let (Some(alen), Some(aty)) = (u16_at(msg, a), u16_at(msg, a + 2)) {
                let alen = alen as usize;
                let Some(body) = msg.get(a + 4..a + alen).filter(|_| alen >= 4) else {
                    break;
                };
                match aty & NLA_TYPE_MASK {
                    // nfqnl_msg_packet_hdr: packet_id (be32), hw_protocol, hook.
                    NFQA_PACKET_HDR => id = be_u64(body, 0, 4).map(|v| v as u32),
                    // nfqnl_msg_packet_timestamp: sec, usec (be64 each).
                    NFQA_TIMESTAMP => {
                        stamp_ns = be_u64(body, 0, 8)
                            .zip(be_u64(body, 8, 8))
                            .map(|(s, us)| s.saturating_mul(1_000_000_000) + us * 1000)
                    }
                    _ => {}
                }
                a += alen.next_multiple_of(4);
            }
            if let Some(id) = id {
                on(Event::Packet { id, stamp_ns });
            }
        }
        off += len.next_multiple_of(4);
    }
}

impl Queue {
    /// Bind `queue` (metadata only, at most `max_len` packets held by the kernel).
    pub fn open(queue: u16, max_len: u32) -> Result<Self, QueueError> {
        let fd = rustix::net::socket(
            AddressFamily::NETLINK,
            SocketType::RAW,
            Some(netlink::NETFILTER),
        )
        .map_err(QueueError::Open)?;
        rustix::net::bind(&fd, &netlink::SocketAddrNetlink::new(0, 0)).map_err(QueueError::Open)?;
        // Room for bursts; a full receive buffer loses packet messages (ENOBUFS).
        let _ = rustix::net::sockopt::set_socket_recv_buffer_size(&fd, 1 << 20);
        let mut q = Self {
            fd,
            queue,
            seq: 0,
            buf: vec![0; 1 << 16],
        };
        // command BIND, pad, pf 0 (ignored by kernels since 3.8).
        q.configure("the bind", NFQA_CFG_CMD, &[NFQNL_CFG_CMD_BIND, 0, 0, 0])?;
        // copy_range (be32) 0, copy_mode META: the verdict needs the id, not the bytes.
        q.configure(
            "the copy mode",
            NFQA_CFG_PARAMS,
            &[0, 0, 0, 0, NFQNL_COPY_META],
        )?;
        q.configure(
            "the queue length",
            NFQA_CFG_QUEUE_MAXLEN,
            &max_len.to_be_bytes(),
        )?;
        Ok(q)
    }

    /// One configuration request, and its acknowledgement (blocking: no packet comes before
    /// the iptables rule, which is added after the bind).
    fn configure(
        &mut self,
        what: &'static str,
        attr: u16,
        payload: &[u8],
    ) -> Result<(), QueueError> {
        self.seq += 1;
        let seq = self.seq;
        let mut out = [0u8; 64];
        let n = request(
            &mut out,
            NFQNL_MSG_CONFIG,
            NLM_F_REQUEST | NLM_F_ACK,
            seq,
            self.queue,
            attr,
            payload,
        );
        self.send(&out[..n])?;
        let queue = self.queue;
        loop {
            let mut answer = None;
            self.receive(RecvFlags::empty(), |e| {
                if let Event::Ack { seq: s, errno } = e {
                    if s == seq {
                        answer = Some(errno);
                    }
                }
            })?;
            match answer {
                Some(0) => return Ok(()),
                Some(e) => {
                    return Err(QueueError::Config {
                        what,
                        queue,
                        errno: Errno::from_raw_os_error(e),
                    })
                }
                None => continue,
            }
        }
    }

    fn send(&self, msg: &[u8]) -> Result<(), QueueError> {
        rustix::net::sendto(
            &self.fd,
            msg,
            SendFlags::empty(),
            &netlink::SocketAddrNetlink::new(0, 0),
        )
        .map(|_| ())
        .map_err(|errno| QueueError::Io {
            what: "send",
            errno,
        })
    }

    /// Accept the packet `id`: the kernel sends it on now.
    pub fn accept(&mut self, id: u32) -> Result<(), QueueError> {
        let mut payload = [0u8; 8];
        payload[..4].copy_from_slice(&NF_ACCEPT.to_be_bytes());
        payload[4..].copy_from_slice(&id.to_be_bytes());
        let mut out = [0u8; 64];
        let n = request(
            &mut out,
            NFQNL_MSG_VERDICT,
            NLM_F_REQUEST,
            0,
            self.queue,
            NFQA_VERDICT_HDR,
            &payload,
        );
        self.send(&out[..n])
    }

    /// Read one datagram without waiting and hand its events to `on`; false if there was
    /// none. ENOBUFS (the receive buffer overflowed: packet messages lost, their packets held
    /// until the queue closes) is an error the caller counts.
    pub fn try_receive(&mut self, on: impl FnMut(Event)) -> Result<bool, QueueError> {
        self.receive(RecvFlags::DONTWAIT, on)
    }

    fn receive(&mut self, flags: RecvFlags, on: impl FnMut(Event)) -> Result<bool, QueueError> {
        match rustix::net::recv(&self.fd, &mut self.buf[..], flags) {
            Ok((n, _)) => {
                parse(&self.buf[..n], on);
                Ok(true)
            }
            Err(Errno::AGAIN) | Err(Errno::INTR) => Ok(false),
            Err(errno) => Err(QueueError::Io {
                what: "receive",
                errno,
            }),
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// A packet message as the kernel sends it: header, nfgenmsg, an NFQA_MARK-like
    /// attribute first, then NFQA_PACKET_HDR.
    fn packet(id: u32, stamp: Option<(u64, u64)>) -> Vec<u8> {
        let mut m = vec![0u8; NLMSG_HDRLEN + NFGENMSG_LEN];
        m.extend_from_slice(&11u16.to_ne_bytes());
        m.extend_from_slice(&(NFQA_PACKET_HDR | 0x8000).to_ne_bytes());
        m.extend_from_slice(&id.to_be_bytes());
        m.extend_from_slice(&[8, 0, 3, 0]);
        m.extend_from_slice(&8u16.to_ne_bytes());
        m.extend_from_slice(&3u16.to_ne_bytes());
        m.extend_from_slice(&[0, 0, 0, 7]);
        if let Some((sec, usec)) = stamp {
            m.extend_from_slice(&20u16.to_ne_bytes());
            m.extend_from_slice(&NFQA_TIMESTAMP.to_ne_bytes());
            m.extend_from_slice(&sec.to_be_bytes());
            m.extend_from_slice(&usec.to_be_bytes());
        }
        let len = m.len() as u32;
        m[0..4].copy_from_slice(&len.to_ne_bytes());
        m[4..6].copy_from_slice(&((NFNL_SUBSYS_QUEUE << 8) | NFQNL_MSG_PACKET).to_ne_bytes());
        m
    }

    #[test]
    fn packet_ids_and_errors_are_read_from_one_datagram() {
        let mut d = packet(41, None);
        d.extend(packet(0x0102_0304, Some((1_700_000_000, 250_001))));
        // An error answering request 9: errno -2 (ENOENT), then the request's header.
        let mut e = vec![0u8; NLMSG_HDRLEN];
        e[0..4].copy_from_slice(&36u32.to_ne_bytes());
        e[4..6].copy_from_slice(&NLMSG_ERROR.to_ne_bytes());
        e[8..12].copy_from_slice(&9u32.to_ne_bytes());
        e.extend_from_slice(&(-2i32).to_ne_bytes());
        e.extend_from_slice(&[0u8; 16]);
        d.extend(e);
        let mut got = Vec::new();
        parse(&d, |ev| got.push(ev));
        assert_eq!(
            got,
            [
                Event::Packet {
                    id: 41,
                    stamp_ns: None
                },
                Event::Packet {
                    id: 0x0102_0304,
                    stamp_ns: Some(1_700_000_000_250_001_000)
                },
                Event::Ack { seq: 9, errno: 2 }
            ]
        );
    }

    #[test]
    fn a_truncated_or_malformed_datagram_yields_what_is_whole() {
        let d = packet(5, None);
        let mut got = Vec::new();
        parse(&d[..d.len() - 3], |ev| got.push(ev));
        assert!(got.is_empty(), "{got:?}");
        // A zero length must not loop forever.
        parse(&[0u8; 32], |ev| got.push(ev));
        assert!(got.is_empty());
        parse(&[], |ev| got.push(ev));
        assert!(got.is_empty());
    }

    #[test]
    fn a_verdict_request_has_the_kernels_layout() {
        let mut out = [0u8; 64];
        let n = request(
            &mut out,
            NFQNL_MSG_VERDICT,
            NLM_F_REQUEST,
            0,
            3,
            NFQA_VERDICT_HDR,
            &[0, 0, 0, 1, 0, 0, 0, 42],
        );
        assert_eq!(n, 32);
        assert_eq!(u32_at(&out, 0), Some(32));
        assert_eq!(u16_at(&out, 4), Some(0x0301));
        assert_eq!(&out[18..20], &[0, 3]);
        assert_eq!(u16_at(&out, 20), Some(12));
        assert_eq!(u16_at(&out, 22), Some(NFQA_VERDICT_HDR));
        assert_eq!(&out[24..32], &[0, 0, 0, 1, 0, 0, 0, 42]);
    }
}
