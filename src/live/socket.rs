//! A SocketCAN raw socket as a record source and a frame sink.
//!
//! - Opening names what is wrong: no such interface, not a CAN interface, interface down,
//!   or a kernel without SocketCAN (with the command that fixes it).
//! - Classic and FD frames both ways (`CAN_RAW_FD_FRAMES`), error frames on request.
//! - Kernel receive timestamps (`SO_TIMESTAMPNS`), or the controller's hardware clock
//!   (`SO_TIMESTAMPING`) when asked and available.
//! - The kernel's count of frames dropped on this socket (`SO_RXQ_OVFL`), a receive
//!   buffer sized up for bursts, id filters installed as kernel CAN filters.
//! - Writing waits out a full transmit queue (`ENOBUFS`) with `poll`, never fails on it.
//!
//! Everything goes through safe wrappers (socketcan, nix); the wire layout of
//! `struct can_frame` / `struct canfd_frame` is encoded and decoded here by hand.
//! Any datagram socket carrying those layouts works too ([`CanIface::from_fd`]): the unit
//! tests use a Unix socket pair, which needs no kernel CAN support.

use crate::error::{Error, Result};
use crate::frame::{Frame, FrameKind, MAX_DATA, Record};
use nix::errno::Errno;
use nix::poll::{PollFd, PollFlags, PollTimeout, poll};
use nix::sys::socket::{self as nsock, ControlMessageOwned, MsgFlags, sockopt};
use socketcan::{CanFdSocket, CanFilter, Socket, SocketOptions};
use std::io::{self, IoSliceMut};
use std::os::fd::{AsFd, AsRawFd, OwnedFd};
use std::sync::Arc;
use std::time::{Duration, SystemTime, UNIX_EPOCH};

/// Size of `struct can_frame`.
pub const CAN_MTU: usize = 16;
/// Size of `struct canfd_frame`.
pub const CANFD_MTU: usize = 72;

const CAN_EFF_FLAG: u32 = 0x8000_0000;
const CAN_RTR_FLAG: u32 = 0x4000_0000;
const CAN_ERR_FLAG: u32 = 0x2000_0000;
const CAN_EFF_MASK: u32 = 0x1FFF_FFFF;
const CAN_SFF_MASK: u32 = 0x7FF;
const CANFD_BRS: u8 = 0x01;
const CANFD_ESI: u8 = 0x02;
const CANFD_FDF: u8 = 0x04;
/// `ARPHRD_CAN`, the link type of every CAN interface in /sys/class/net/*/type.
const ARPHRD_CAN: u32 = 280;
const IFF_UP: u32 = 0x1;

/// Encode a frame in the kernel's layout; returns the datagram length (16 or 72).
pub fn encode(f: &Frame, buf: &mut [u8; CANFD_MTU]) -> usize {
    buf.fill(0);
    let mut id = if f.extended || f.kind == FrameKind::Error {
        (f.id & CAN_EFF_MASK) | if f.extended { CAN_EFF_FLAG } else { 0 }
    } else {
        f.id & CAN_SFF_MASK
    };
    match f.kind {
        FrameKind::Remote => id |= CAN_RTR_FLAG,
        FrameKind::Error => id = (f.id & CAN_EFF_MASK) | CAN_ERR_FLAG,
        FrameKind::Data => {}
    }
    buf[..4].copy_from_slice(&id.to_ne_bytes());
    if f.fd && f.kind == FrameKind::Data {
        let n = (f.len as usize).min(MAX_DATA);
        buf[4] = n as u8;
        buf[5] = CANFD_FDF | if f.brs { CANFD_BRS } else { 0 } | if f.esi { CANFD_ESI } else { 0 };
        buf[8..8 + n].copy_from_slice(&f.payload[..n]);
        CANFD_MTU
    } else {
        let n = (f.len as usize).min(8);
        buf[4] = n as u8;
        if n == 8
            && let Some(d) = f.raw_dlc
        {
            buf[7] = d;
        }
        if f.kind != FrameKind::Remote {
            buf[8..8 + n].copy_from_slice(&f.payload[..n]);
        }
        CAN_MTU
    }
}

/// Decode a datagram in the kernel's layout (16 bytes classic, 72 bytes FD).
pub fn decode(buf: &[u8]) -> io::Result<Frame> {
    let bad = |what: String| io::Error::new(io::ErrorKind::InvalidData, what);
    if buf.len() != CAN_MTU && buf.len() != CANFD_MTU {
        return Err(bad(format!(
            "a CAN socket delivered {} bytes (expected {CAN_MTU} or {CANFD_MTU})",
            buf.len()
        )));
    }
    let raw = u32::from_ne_bytes([buf[0], buf[1], buf[2], buf[3]]);
    let mut f = Frame {
        extended: raw & CAN_EFF_FLAG != 0,
        ..Frame::default()
    };
    f.id = if f.extended {
        raw & CAN_EFF_MASK
    } else {
        raw & CAN_SFF_MASK
    };
    let len = buf[4] as usize;
    if buf.len() == CANFD_MTU {
        if len > MAX_DATA {
            return Err(bad(format!("CAN FD frame with length {len}")));
        }
        f.fd = true;
        f.brs = buf[5] & CANFD_BRS != 0;
        f.esi = buf[5] & CANFD_ESI != 0;
    } else if len > 8 {
        return Err(bad(format!("classic CAN frame with length {len}")));
    }
    f.len = len as u8;
    f.payload[..len].copy_from_slice(&buf[8..8 + len]);
    if raw & CAN_ERR_FLAG != 0 {
        f.kind = FrameKind::Error;
        f.id = raw & CAN_EFF_MASK;
        f.extended = true;
        f.fd = false;
    } else if raw & CAN_RTR_FLAG != 0 && !f.fd {
        f.kind = FrameKind::Remote;
        f.payload = [0; MAX_DATA];
    }
    if !f.fd && len == 8 && (9..=15).contains(&buf[7]) {
        f.raw_dlc = Some(buf[7]);
    }
    Ok(f)
}

/// One kernel CAN filter: a frame passes when `received_id & mask == id & mask`.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct IdFilter {
    pub id: u32,
    pub extended: bool,
    pub mask: u32,
}

impl IdFilter {
    /// Exactly this id (standard or extended).
    pub fn exact(id: u32, extended: bool) -> Self {
        IdFilter {
            id,
            extended,
            mask: if extended { CAN_EFF_MASK } else { CAN_SFF_MASK },
        }
    }

    /// Parse a list like `0AA,224,18FEF100` (hex; 8 digits = extended, as in candump logs)
    /// or `123:7F0` (`id:mask`, like candump's filters).
    pub fn parse_list(s: &str) -> std::result::Result<Vec<IdFilter>, String> {
        let mut out = Vec::new();
        for tok in s.split(',').map(str::trim).filter(|t| !t.is_empty()) {
            let (id_s, mask_s) = match tok.split_once(':') {
                Some((a, b)) => (a, Some(b)),
                None => (tok, None),
            };
            let id = u32::from_str_radix(id_s, 16)
                .map_err(|_| format!("bad CAN id '{id_s}' in '{tok}' (expected hex like 0AA)"))?;
            let extended = id_s.len() > 3 || id > CAN_SFF_MASK;
            if id > CAN_EFF_MASK {
                return Err(format!("CAN id {id_s} is longer than 29 bits"));
            }
            let mut f = IdFilter::exact(id, extended);
            if let Some(m) = mask_s {
                f.mask = u32::from_str_radix(m, 16)
                    .map_err(|_| format!("bad mask '{m}' in '{tok}' (expected hex)"))?;
            }
            out.push(f);
        }
        if out.is_empty() {
            return Err("empty id list".into());
        }
        Ok(out)
    }

    /// True when `f` passes this filter (the same rule the kernel applies).
    pub fn matches(&self, f: &Frame) -> bool {
        f.kind != FrameKind::Error
            && f.extended == self.extended
            && (f.id & self.mask) == (self.id & self.mask)
    }

    fn kernel(&self) -> CanFilter {
        // The kernel compares the EFF and RTR flag bits too when they are in the mask:
        // match the frame format exactly, accept data and remote frames.
        let flag = if self.extended { CAN_EFF_FLAG } else { 0 };
        CanFilter::new(self.id | flag, (self.mask & CAN_EFF_MASK) | CAN_EFF_FLAG)
    }
}

/// Which receive timestamps to use.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, clap::ValueEnum)]
pub enum Timestamps {
    /// Kernel receive time (`SO_TIMESTAMPNS`, wall clock) — what candump shows.
    #[default]
    Kernel,
    /// The controller's hardware clock when the interface has one, else the kernel's.
    Hardware,
}

/// How to open the socket.
#[derive(Clone, Debug, Default)]
pub struct OpenOptions {
    /// Kernel filters; empty = every frame.
    pub filters: Vec<IdFilter>,
    /// Receive error frames (all error classes).
    pub error_frames: bool,
    /// Receive buffer to ask for, bytes (0 = leave the default).
    pub rcvbuf: usize,
    pub timestamps: Timestamps,
    /// See our own transmitted frames on this socket (`CAN_RAW_RECV_OWN_MSGS`).
    pub recv_own: bool,
}

/// What one receive produced.
#[derive(Clone, Debug, PartialEq)]
pub struct Received {
    pub record: Record,
    /// The kernel's running count of frames this socket dropped (`SO_RXQ_OVFL`), when known.
    pub drops: Option<u32>,
}

/// Link state of a network interface, from /sys/class/net.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum LinkState {
    Missing,
    NotCan,
    Down,
    Up,
}

/// The state of interface `name`.
pub fn link_state(name: &str) -> LinkState {
    let dir = std::path::Path::new("/sys/class/net").join(name);
    let read = |f: &str| {
        std::fs::read_to_string(dir.join(f)).ok().and_then(|s| {
            let s = s.trim();
            s.strip_prefix("0x")
                .map(|h| u32::from_str_radix(h, 16).ok())
                .unwrap_or_else(|| s.parse().ok())
        })
    };
    let Some(ty) = read("type") else {
        return LinkState::Missing;
    };
    if ty != ARPHRD_CAN {
        return LinkState::NotCan;
    }
    match read("flags") {
        Some(fl) if fl & IFF_UP != 0 => LinkState::Up,
        _ => LinkState::Down,
    }
}

/// The MTU of interface `name` (16 classic CAN, 72 CAN FD), if readable.
pub fn link_mtu(name: &str) -> Option<usize> {
    std::fs::read_to_string(format!("/sys/class/net/{name}/mtu"))
        .ok()?
        .trim()
        .parse()
        .ok()
}

fn no_socketcan() -> bool {
    matches!(
        nsock::socket(
            nsock::AddressFamily::Can,
            nsock::SockType::Raw,
            nsock::SockFlag::empty(),
            nsock::SockProtocol::CanRaw,
        ),
        Err(Errno::EAFNOSUPPORT) | Err(Errno::EPROTONOSUPPORT)
    )
}

const NO_SOCKETCAN: &str = "this kernel has no SocketCAN (socket(AF_CAN) is not supported): \
     load it with `sudo modprobe can-raw` (and `sudo modprobe vcan` for a virtual bus)";

/// An error for interface `name` not being usable, worded for the user.
pub fn iface_error(name: &str, state: LinkState) -> Error {
    match state {
        LinkState::Missing if no_socketcan() => Error::other(format!(
            "no CAN interface '{name}': there is no such network interface, and {NO_SOCKETCAN}"
        )),
        LinkState::Missing => Error::other(format!(
            "no CAN interface '{name}': there is no such network interface \
             (for a virtual bus: sudo ip link add dev {name} type vcan && sudo ip link set {name} up)"
        )),
        LinkState::NotCan => Error::other(format!(
            "'{name}' is a network interface but not a CAN interface"
        )),
        LinkState::Down => Error::other(format!(
            "CAN interface '{name}' is down (bring it up: sudo ip link set {name} up)"
        )),
        LinkState::Up => Error::other(format!("CAN interface '{name}' cannot be used")),
    }
}

/// One datagram: its length, kernel timestamp (ns) and the drop counter.
type RawRecv = (usize, Option<u64>, Option<u32>);

/// A raw CAN socket bound to one interface.
pub struct CanIface {
    sock: CanFdSocket,
    name: Arc<str>,
    cmsg: Vec<u8>,
    hw: bool,
    /// Send retries caused by a full transmit queue.
    pub enobufs_waits: u64,
}

impl CanIface {
    /// Open interface `name` for reading and writing classic and FD frames.
    pub fn open(name: &str, opts: &OpenOptions) -> Result<CanIface> {
        let state = link_state(name);
        // A missing entry in /sys is left to the socket to confirm (ENODEV).
        if state != LinkState::Up && state != LinkState::Missing {
            return Err(iface_error(name, state));
        }
        let sock = CanFdSocket::open(name).map_err(|e| match e.raw_os_error() {
            Some(libc::ENODEV) => iface_error(name, LinkState::Missing),
            Some(libc::EAFNOSUPPORT) | Some(libc::EPROTONOSUPPORT) => {
                Error::other(format!("cannot open '{name}': {NO_SOCKETCAN}"))
            }
            _ => Error::io(format!("opening CAN interface {name}"), e),
        })?;
        let ctx = |what: &str, e: io::Error| Error::io(format!("{name}: {what}"), e);
        if !opts.filters.is_empty() {
            let fs: Vec<CanFilter> = opts.filters.iter().map(IdFilter::kernel).collect();
            sock.set_filters(&fs)
                .map_err(|e| ctx("installing the CAN id filters", e))?;
        }
        if opts.error_frames {
            sock.set_error_filter_accept_all()
                .map_err(|e| ctx("enabling error frames", e))?;
        }
        if opts.recv_own {
            sock.set_recv_own_msgs(true)
                .map_err(|e| ctx("enabling CAN_RAW_RECV_OWN_MSGS", e))?;
        }
        let mut iface = CanIface::from_socket(sock, name);
        iface.set_rcvbuf(opts.rcvbuf);
        iface.hw = opts.timestamps == Timestamps::Hardware && iface.sock.has_hw_timestamps();
        if iface.hw {
            use socketcan::timestamp::*;
            iface
                .sock
                .set_timestamping(
                    SOF_TIMESTAMPING_RX_HARDWARE
                        | SOF_TIMESTAMPING_RAW_HARDWARE
                        | SOF_TIMESTAMPING_OPT_CMSG,
                )
                .map_err(|e| ctx("enabling hardware timestamps", e))?;
        }
        Ok(iface)
    }

    /// Wrap any datagram socket carrying `can_frame` / `canfd_frame` datagrams
    /// (a Unix socket pair in tests). Kernel timestamps and the drop counter are enabled
    /// where the socket supports them.
    pub fn from_fd(fd: OwnedFd, name: &str) -> CanIface {
        CanIface::from_socket(CanFdSocket::from(fd), name)
    }

    fn from_socket(sock: CanFdSocket, name: &str) -> CanIface {
        // Both are SOL_SOCKET options, so they work on any socket; failure only loses the
        // timestamp (replaced by the read time) or the drop count.
        let _ = sock.set_recv_timestamp(true);
        let _ = nsock::setsockopt(&sock, sockopt::RxqOvfl, &1);
        CanIface {
            sock,
            name: Arc::from(name),
            cmsg: vec![0u8; 256],
            hw: false,
            enobufs_waits: 0,
        }
    }

    /// Ask for a receive buffer of `bytes` (forced past rmem_max when permitted);
    /// returns what the kernel granted.
    pub fn set_rcvbuf(&self, bytes: usize) -> Option<usize> {
        if bytes > 0 && nsock::setsockopt(&self.sock, sockopt::RcvBufForce, &bytes).is_err() {
            let _ = nsock::setsockopt(&self.sock, sockopt::RcvBuf, &bytes);
        }
        nsock::getsockopt(&self.sock, sockopt::RcvBuf).ok()
    }

    /// The interface name, as it appears in records.
    pub fn name(&self) -> &Arc<str> {
        &self.name
    }

    /// Wait up to `timeout` for a frame (`None` = forever). `Ok(None)` on timeout.
    /// A down or vanished interface is an error (`ENETDOWN` / `ENODEV`).
    pub fn recv(&mut self, timeout: Option<Duration>) -> io::Result<Option<Received>> {
        let mut buf = [0u8; CANFD_MTU];
        // Try at once (a busy bus needs no poll); wait only when nothing is queued.
        let (n, ts, drops) = match self.recv_raw(&mut buf, timeout.is_some())? {
            Some(got) => got,
            None => {
                let Some(t) = timeout else { return Ok(None) };
                let mut fds = [PollFd::new(self.sock.as_fd(), PollFlags::POLLIN)];
                let ms = PollTimeout::try_from(t.as_millis().min(i32::MAX as u128) as i32)
                    .unwrap_or(PollTimeout::MAX);
                match poll(&mut fds, ms) {
                    Ok(0) | Err(Errno::EINTR) => return Ok(None),
                    Ok(_) => {}
                    Err(e) => return Err(e.into()),
                }
                match self.recv_raw(&mut buf, true)? {
                    Some(got) => got,
                    None => return Ok(None),
                }
            }
        };
        self.received(&buf, n, ts, drops).map(Some)
    }

    /// A frame already queued, without waiting (`Ok(None)` when the queue is empty).
    /// After a down interface was reported, this still returns the frames received before.
    pub fn try_recv(&mut self) -> io::Result<Option<Received>> {
        let mut buf = [0u8; CANFD_MTU];
        match self.recv_raw(&mut buf, true)? {
            Some((n, ts, drops)) => self.received(&buf, n, ts, drops).map(Some),
            None => Ok(None),
        }
    }

    fn received(
        &self,
        buf: &[u8; CANFD_MTU],
        n: usize,
        ts: Option<u64>,
        drops: Option<u32>,
    ) -> io::Result<Received> {
        let frame = decode(&buf[..n.min(CANFD_MTU)])?;
        Ok(Received {
            record: Record {
                t_ns: ts.unwrap_or_else(now_ns),
                channel: self.name.clone(),
                frame,
                dir: None,
            },
            drops,
        })
    }

    /// One `recvmsg` (non-blocking with `dontwait`): bytes, timestamp, drop counter;
    /// `None` when nothing was queued.
    fn recv_raw(
        &mut self,
        buf: &mut [u8; CANFD_MTU],
        dontwait: bool,
    ) -> io::Result<Option<RawRecv>> {
        let mut iov = [IoSliceMut::new(buf)];
        let flags = if dontwait {
            MsgFlags::MSG_DONTWAIT
        } else {
            MsgFlags::empty()
        };
        let msg = match nsock::recvmsg::<()>(
            self.sock.as_raw_fd(),
            &mut iov,
            Some(&mut self.cmsg),
            flags,
        ) {
            Ok(m) => m,
            Err(Errno::EAGAIN) | Err(Errno::EINTR) => return Ok(None),
            Err(e) => return Err(e.into()),
        };
        let mut ts = None;
        let mut drops = None;
        if let Ok(cmsgs) = msg.cmsgs() {
            for c in cmsgs {
                match c {
                    ControlMessageOwned::ScmTimestampns(t) if !self.hw => {
                        ts = Some(t.tv_sec() as u64 * 1_000_000_000 + t.tv_nsec() as u64);
                    }
                    ControlMessageOwned::ScmTimestampsns(t) if self.hw => {
                        let h = t.hw_raw;
                        if h.tv_sec() != 0 || h.tv_nsec() != 0 {
                            ts = Some(h.tv_sec() as u64 * 1_000_000_000 + h.tv_nsec() as u64);
                        }
                    }
                    ControlMessageOwned::RxqOvfl(d) => drops = Some(d),
                    _ => {}
                }
            }
        }
        Ok(Some((msg.bytes, ts, drops)))
    }

    /// Send one frame. A full transmit queue (`ENOBUFS`, `EAGAIN`) is waited out with
    /// `poll` and retried; other errors are returned.
    pub fn send(&mut self, f: &Frame) -> io::Result<()> {
        let mut buf = [0u8; CANFD_MTU];
        let n = encode(f, &mut buf);
        loop {
            match nsock::send(self.sock.as_raw_fd(), &buf[..n], MsgFlags::empty()) {
                Ok(_) => return Ok(()),
                Err(Errno::ENOBUFS) | Err(Errno::EAGAIN) => {
                    self.enobufs_waits += 1;
                    let mut fds = [PollFd::new(self.sock.as_fd(), PollFlags::POLLOUT)];
                    // A CAN socket reports POLLOUT as soon as its own send buffer has room,
                    // which may be before the device queue has; back off a little too.
                    let _ = poll(&mut fds, PollTimeout::from(10u8));
                    std::thread::sleep(Duration::from_micros(100));
                }
                Err(Errno::EINTR) => {}
                Err(e) => return Err(e.into()),
            }
        }
    }
}

/// Wall-clock time now, in ns since the Unix epoch.
pub fn now_ns() -> u64 {
    SystemTime::now()
        .duration_since(UNIX_EPOCH)
        .map(|d| d.as_nanos() as u64)
        .unwrap_or(0)
}

#[cfg(test)]
mod tests {
    use super::*;
    use std::os::unix::net::UnixDatagram;

    fn pair() -> (CanIface, CanIface) {
        let (a, b) = UnixDatagram::pair().unwrap();
        (
            CanIface::from_fd(OwnedFd::from(a), "vcan0"),
            CanIface::from_fd(OwnedFd::from(b), "vcan0"),
        )
    }

    #[test]
    fn classic_layout_matches_struct_can_frame() {
        // struct can_frame { canid_t can_id; u8 len; u8 pad; u8 res0; u8 len8_dlc; u8 data[8]; }
        let f = Frame::classic(0x123, false, &[0xDE, 0xAD]);
        let mut buf = [0u8; CANFD_MTU];
        assert_eq!(encode(&f, &mut buf), 16);
        assert_eq!(
            &buf[..16],
            &[0x23, 0x01, 0, 0, 2, 0, 0, 0, 0xDE, 0xAD, 0, 0, 0, 0, 0, 0]
        );
        let e = Frame::classic(0x123, true, &[]);
        encode(&e, &mut buf);
        assert_eq!(&buf[..5], &[0x23, 0x01, 0, 0x80, 0]);
    }

    #[test]
    fn fd_layout_matches_struct_canfd_frame() {
        let f = Frame::fd(0x456, false, &[1, 2, 3, 4, 5, 6, 7, 8, 9, 10, 11, 12], true);
        let mut buf = [0u8; CANFD_MTU];
        assert_eq!(encode(&f, &mut buf), 72);
        assert_eq!(
            &buf[..8],
            &[0x56, 0x04, 0, 0, 12, CANFD_FDF | CANFD_BRS, 0, 0]
        );
        assert_eq!(buf[8 + 11], 12);
        assert_eq!(decode(&buf).unwrap(), f);
    }

    #[test]
    fn remote_error_and_raw_dlc_round_trip() {
        let mut buf = [0u8; CANFD_MTU];
        let mut r = Frame::classic(0x7FF, false, &[]);
        r.kind = FrameKind::Remote;
        r.len = 4;
        let n = encode(&r, &mut buf);
        assert_eq!(
            u32::from_ne_bytes(buf[..4].try_into().unwrap()),
            0x4000_07FF
        );
        assert_eq!(decode(&buf[..n]).unwrap(), r);

        let mut d = Frame::classic(0x1ABCDE, true, &[9; 8]);
        d.raw_dlc = Some(13);
        let n = encode(&d, &mut buf);
        assert_eq!(buf[7], 13);
        assert_eq!(decode(&buf[..n]).unwrap(), d);

        // Error frame: CAN_ERR_FLAG | CAN_ERR_BUSOFF (0x40), 8 data bytes.
        let mut e = Frame::classic(0x40, true, &[0, 0, 0, 0, 0, 0, 0, 0]);
        e.kind = FrameKind::Error;
        let n = encode(&e, &mut buf);
        assert_eq!(
            u32::from_ne_bytes(buf[..4].try_into().unwrap()),
            0x2000_0040
        );
        assert_eq!(decode(&buf[..n]).unwrap(), e);
    }

    #[test]
    fn bad_datagram_lengths_are_errors() {
        assert!(decode(&[0u8; 15]).is_err());
        let mut b = [0u8; 16];
        b[4] = 9;
        assert!(decode(&b).is_err());
    }

    #[test]
    fn frames_cross_a_socket_pair_with_timestamps() {
        let (mut tx, mut rx) = pair();
        let before = now_ns();
        let frames = [
            Frame::classic(0x0AA, false, &[1, 2, 3]),
            Frame::fd(0x12345, true, &[7; 64], false),
            Frame::classic(0x224, false, &[]),
        ];
        for f in &frames {
            tx.send(f).unwrap();
        }
        for f in &frames {
            let got = rx.recv(Some(Duration::from_secs(1))).unwrap().unwrap();
            assert_eq!(&got.record.frame, f);
            assert_eq!(&*got.record.channel, "vcan0");
            // SO_TIMESTAMPNS works on Unix sockets too: a kernel stamp, not a later read time.
            assert!(got.record.t_ns >= before && got.record.t_ns <= now_ns());
        }
        assert!(rx.recv(Some(Duration::from_millis(20))).unwrap().is_none());
    }

    #[test]
    fn a_full_queue_is_waited_out_not_fatal() {
        let (a, b) = UnixDatagram::pair().unwrap();
        // Non-blocking, so that a full queue shows up as EAGAIN, as ENOBUFS does on CAN.
        a.set_nonblocking(true).unwrap();
        let mut tx = CanIface::from_fd(OwnedFd::from(a), "vcan0");
        let mut rx = CanIface::from_fd(OwnedFd::from(b), "vcan0");
        let n = 2000u32;
        let reader = std::thread::spawn(move || {
            std::thread::sleep(Duration::from_millis(50));
            let mut got = Vec::new();
            while got.len() < n as usize {
                match rx.recv(Some(Duration::from_secs(2))).unwrap() {
                    Some(r) => got.push(r.record.frame),
                    None => break,
                }
            }
            got
        });
        for i in 0..n {
            tx.send(&Frame::classic(i & 0x7FF, false, &i.to_le_bytes()))
                .unwrap();
        }
        let got = reader.join().unwrap();
        assert_eq!(got.len(), n as usize, "no frame lost");
        assert!(
            got.iter()
                .enumerate()
                .all(|(i, f)| f.data() == (i as u32).to_le_bytes())
        );
        assert!(tx.enobufs_waits > 0, "the queue was full at least once");
    }

    #[test]
    fn id_lists_parse_like_candump_ids() {
        let f = IdFilter::parse_list("0AA,224, 18FEF100,00000123,7F0:7F0").unwrap();
        assert_eq!(f[0], IdFilter::exact(0xAA, false));
        assert_eq!(f[1], IdFilter::exact(0x224, false));
        assert_eq!(f[2], IdFilter::exact(0x18FEF100, true));
        assert_eq!(f[3], IdFilter::exact(0x123, true), "8 digits mean extended");
        assert_eq!(f[4].mask, 0x7F0);
        assert!(f[4].matches(&Frame::classic(0x7F5, false, &[])));
        assert!(!f[4].matches(&Frame::classic(0x705, false, &[])));
        assert!(!f[0].matches(&Frame::classic(0xAA, true, &[])));
        assert!(IdFilter::parse_list("xyz").unwrap_err().contains("xyz"));
        assert!(IdFilter::parse_list("").is_err());
        assert!(IdFilter::parse_list("3FFFFFFF").is_err());
    }

    #[test]
    fn missing_interface_is_named() {
        let e = CanIface::open("nosuchcan7", &OpenOptions::default())
            .err()
            .unwrap()
            .to_string();
        assert!(e.contains("'nosuchcan7'"), "{e}");
        assert!(e.contains("no such network interface"), "{e}");
    }
}
