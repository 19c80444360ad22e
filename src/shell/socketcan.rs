//! SocketCAN on tokio, with the kernel's receive timestamp and drop counter of every frame.
//! One of the crate's two modules with `unsafe` code (`recvmsg`, `write`, `getsockopt`, each with
//! its `SAFETY:` comment; the other is `shell/rt.rs`): the `socketcan` crate has no reader that
//! returns both control messages.
//!
//! The socket is opened with the `socketcan` crate (interface lookup, bind, error filter) and
//! driven by tokio's `AsyncFd`. Frames are read with `recvmsg(2)` ourselves because two things
//! the bench needs arrive only as control messages, which the crate's readers do not return
//! together:
//!
//! - `SO_TIMESTAMPNS`: the kernel's receive time of the frame (when the driver handed it to the
//!   stack), not the time user space got around to reading it;
//! - `SO_RXQ_OVFL`: the socket's cumulative count of frames the kernel dropped because our receive
//!   queue was full, as it stood when the frame was queued. `stats` also asks the socket itself
//!   (`SO_MEMINFO`), for the drops after the last frame that fitted. With both,
//!   `received + dropped = sent` can be checked exactly.
//!
//! Error frames are enabled (all classes) and classified in [`crate::can::error`].
//!
//! CAN FD: [`SocketCan::open_with`] with `fd` sets `CAN_RAW_FD_FRAMES`; the socket then reads
//! classic frames and FD frames alike into a `struct canfd_frame` (the size `recvmsg` returns,
//! 16 or 72 bytes, tells which) and writes FD frames as `canfd_frame` (72 bytes), classic ones
//! as `can_frame`. A classic socket (`open`) is unchanged: the kernel gives it no FD frames, and
//! sending one through it is refused before the write ([`TransportError::FdNotEnabled`]). The
//! interface must take FD frames too (mtu 72: a vcan's default, `ip link set vcan0 mtu 72`; a CAN
//! FD controller with `fd on`), else the kernel refuses FD frames longer than 8 bytes.
//! A full transmit queue answers `ENOBUFS`; [`SocketCan::send`] retries with a bounded backoff
//! and counts every retry, so a stuck bus ends in an error, never a hang.

use super::transport::{FrameSink, FrameSource, SinkStats, SourceStats, TransportError};
use crate::can::frame::{Frame, FrameKind, TimedFrame};
use socketcan::{Socket, SocketOptions};
use std::os::fd::AsRawFd;
use tokio::io::unix::AsyncFd;
use tokio::io::Interest;

const CAN_EFF_FLAG: u32 = 0x8000_0000;
const CAN_RTR_FLAG: u32 = 0x4000_0000;
const CAN_ERR_FLAG: u32 = 0x2000_0000;

/// Retry bound for ENOBUFS: 200 attempts with backoff up to 5 ms, about half a second at most.
const SEND_ATTEMPTS: u32 = 200;

/// A raw CAN socket bound to one interface.
pub struct SocketCan {
    fd: AsyncFd<socketcan::CanSocket>,
    iface: String,
    /// Opened with `CAN_RAW_FD_FRAMES` (CAN FD frames in and out).
    can_fd: bool,
    /// This socket's own counts (its drop counter starts at 0 with each socket).
    stats: SourceStats,
    /// What the sockets before a reopen received and dropped.
    earlier: SourceStats,
    sink: SinkStats,
    /// The receive buffer asked for (given again to a reopened socket), forced or not.
    receive_buffer: Option<(i32, bool)>,
    /// The interface was down when the socket was bound ([`SocketCan::open_even_if_down`]):
    /// the first receive says so, as the kernel would have for a bus that went away.
    down_at_open: Option<std::io::Error>,
}

/// One of the interface's own counters in sysfs (`/sys/class/net/IFACE/statistics/NAME`, e.g.
/// `rx_dropped`, `tx_packets`); `None` where it has none.
pub fn interface_counter(iface: &str, name: &str) -> Option<u64> {
    std::fs::read_to_string(format!("/sys/class/net/{iface}/statistics/{name}"))
        .ok()
        .and_then(|t| t.trim().parse().ok())
}

/// Frames the interface itself dropped on receive so far, below any socket (a controller
/// overrun on hardware, a full backlog on vcan): the sum of its `rx_dropped`, `rx_over_errors`
/// and `rx_fifo_errors` counters in sysfs; `None` where the interface has no statistics.
pub fn interface_rx_drops(iface: &str) -> Option<u64> {
    let dropped = interface_counter(iface, "rx_dropped")?;
    let other = |name| interface_counter(iface, name).unwrap_or(0);
    Some(dropped + other("rx_over_errors") + other("rx_fifo_errors"))
}

impl SocketCan {
    /// Opens `iface` (e.g. `vcan0`) for classic CAN; must be called inside a tokio runtime.
    pub fn open(iface: &str) -> Result<Self, TransportError> {
        Self::open_with(iface, false)
    }

    /// Opens `iface`, for CAN FD frames too when `fd` (`[bus] fd = true`): `CAN_RAW_FD_FRAMES`
    /// is set, and FD frames are read and written besides classic ones. A reopen keeps it.
    pub fn open_with(iface: &str, fd: bool) -> Result<Self, TransportError> {
        Self::open_mode(iface, fd, false)
    }

    /// [`SocketCan::open_with`], where an interface that exists but is down is not an error: the
    /// socket is bound to it, and its first receive fails as a bus that went away does, so the
    /// live loop treats it as an outage from the start and reopens once the interface is up.
    pub fn open_even_if_down(iface: &str, fd: bool) -> Result<Self, TransportError> {
        Self::open_mode(iface, fd, true)
    }

    fn open_mode(iface: &str, fd: bool, down_ok: bool) -> Result<Self, TransportError> {
        let (sock, down_at_open) = Self::bind_or_down(iface, fd, down_ok)?;
        Ok(SocketCan {
            fd: sock,
            iface: iface.to_string(),
            can_fd: fd,
            stats: SourceStats::default(),
            earlier: SourceStats::default(),
            sink: SinkStats::default(),
            receive_buffer: None,
            down_at_open,
        })
    }

    /// A socket bound to `iface`, set up for the bench; an error if the interface is not up.
    fn bind(iface: &str, can_fd: bool) -> Result<AsyncFd<socketcan::CanSocket>, TransportError> {
        Self::bind_or_down(iface, can_fd, false).map(|(s, _)| s)
    }

    /// [`SocketCan::bind`]; with `down_ok`, an interface that is down gives the socket and the
    /// error it would have been (ENETDOWN).
    #[allow(clippy::type_complexity)]
    fn bind_or_down(
        iface: &str,
        can_fd: bool,
        down_ok: bool,
    ) -> Result<(AsyncFd<socketcan::CanSocket>, Option<std::io::Error>), TransportError> {
        let io = |context: &'static str| {
            move |source| TransportError::Io {
                iface: iface.to_string(),
                context,
                source,
            }
        };
        let sock = socketcan::CanSocket::open(iface).map_err(io("open"))?;
        sock.set_nonblocking(true).map_err(io("set non-blocking"))?;
        sock.set_error_filter_accept_all().map_err(io("enable error frames"))?;
        sock.set_recv_timestamp(true).map_err(io("enable SO_TIMESTAMPNS"))?;
        sock.set_socket_option_int(libc::SOL_SOCKET, libc::SO_RXQ_OVFL, 1)
            .map_err(io("enable SO_RXQ_OVFL"))?;
        if can_fd {
            sock.set_socket_option_int(libc::SOL_CAN_RAW, libc::CAN_RAW_FD_FRAMES, 1)
                .map_err(io("enable CAN_RAW_FD_FRAMES"))?;
        }
        // Binding to an interface that is down succeeds, with ENETDOWN pending on the socket:
        // take it here, so that a reopen says "still down" instead of a bus that fails at once.
        let down = match socket2::SockRef::from(&sock).take_error() {
            Ok(None) => None,
            Ok(Some(e)) if down_ok && e.raw_os_error() == Some(libc::ENETDOWN) => Some(e),
            Ok(Some(e)) => return Err(io("bind")(e)),
            Err(e) => return Err(io("SO_ERROR")(e)),
        };
        // `AsyncFd::new` is deprecated in this tokio for a replacement it does not ship yet.
        #[allow(deprecated)]
        let fd = AsyncFd::new(sock).map_err(io("register with tokio"))?;
        Ok((fd, down))
    }

    /// Sets the receive buffer size (SO_RCVBUF), e.g. to provoke or avoid drops.
    pub fn set_receive_buffer(&mut self, bytes: i32) -> Result<(), TransportError> {
        self.receive_buffer = Some((bytes, false));
        self.fd
            .get_ref()
            .set_socket_option_int(libc::SOL_SOCKET, libc::SO_RCVBUF, bytes)
            .map_err(|source| TransportError::Io {
                iface: self.iface.clone(),
                context: "set SO_RCVBUF",
                source,
            })
    }

    /// Sets the receive buffer beyond `rmem_max` (SO_RCVBUFFORCE; needs CAP_NET_ADMIN), falling
    /// back to SO_RCVBUF.
    pub fn force_receive_buffer(&mut self, bytes: i32) -> Result<(), TransportError> {
        let r = self.force_receive_buffer_once(bytes);
        self.receive_buffer = Some((bytes, true));
        r
    }

    fn force_receive_buffer_once(&mut self, bytes: i32) -> Result<(), TransportError> {
        match self
            .fd
            .get_ref()
            .set_socket_option_int(libc::SOL_SOCKET, libc::SO_RCVBUFFORCE, bytes)
        {
            Ok(()) => Ok(()),
            Err(_) => self.set_receive_buffer(bytes),
        }
    }

    pub fn iface(&self) -> &str {
        &self.iface
    }

    /// Whether the socket takes CAN FD frames (opened with `fd`).
    pub fn is_fd(&self) -> bool {
        self.can_fd
    }

    fn try_read(&mut self) -> Result<Option<TimedFrame>, TransportError> {
        if let Some(source) = self.down_at_open.take() {
            return Err(TransportError::Io {
                iface: self.iface.clone(),
                context: "bind (the interface was down at the start)",
                source,
            });
        }
        match recv_raw(self.fd.as_raw_fd()) {
            Ok(r) => Ok(Some(self.account(r))),
            Err(e) if e.kind() == std::io::ErrorKind::WouldBlock => Ok(None),
            Err(source) => Err(TransportError::Io {
                iface: self.iface.clone(),
                context: "recvmsg",
                source,
            }),
        }
    }

    fn account(&mut self, (frame, t_ns, dropped): (Frame, Option<u64>, Option<u32>)) -> TimedFrame {
        self.stats.received += 1;
        if frame.kind == FrameKind::Error {
            self.stats.error_frames += 1;
        }
        if let Some(d) = dropped {
            // Cumulative per socket; 32-bit, so keep the high part ourselves.
            let low = self.stats.dropped & 0xFFFF_FFFF;
            let mut total = (self.stats.dropped & !0xFFFF_FFFF) | d as u64;
            if (d as u64) < low {
                total += 1 << 32;
            }
            self.stats.dropped = total;
        }
        let t_ns = t_ns.unwrap_or_else(|| {
            self.stats.missing_timestamps += 1;
            crate::shell::unix_time_ns()
        });
        TimedFrame { t_ns, frame }
    }
}

/// `recvmsg` of one frame with its control messages: into a `struct canfd_frame`, which a
/// classic `can_frame` fills the first 16 bytes of (the same header, the data at the same
/// offset); the size read says which it was.
fn recv_raw(fd: i32) -> std::io::Result<(Frame, Option<u64>, Option<u32>)> {
    // SAFETY: canfd_frame is plain old data (integers and a byte array): all zeros is valid.
    let mut raw: libc::canfd_frame = unsafe { std::mem::zeroed() };
    let mut iov = libc::iovec {
        iov_base: &mut raw as *mut libc::canfd_frame as *mut libc::c_void,
        iov_len: std::mem::size_of::<libc::canfd_frame>(),
    };
    let mut control = [0u64; 16];
    // SAFETY: msghdr is plain old data (null pointers and zero lengths are valid); it is
    // pointed at live buffers of the stated sizes below.
    let mut msg: libc::msghdr = unsafe { std::mem::zeroed() };
    msg.msg_iov = &mut iov;
    msg.msg_iovlen = 1;
    msg.msg_control = control.as_mut_ptr() as *mut libc::c_void;
    msg.msg_controllen = std::mem::size_of_val(&control) as _;
    // SAFETY: `msg` points at `iov` (one live canfd_frame) and `control`, both alive for the
    // call and of the sizes stated; MSG_DONTWAIT keeps the call from blocking.
    let n = unsafe { libc::recvmsg(fd, &mut msg, libc::MSG_DONTWAIT) };
    if n < 0 {
        return Err(std::io::Error::last_os_error());
    }
    let fd_frame = match n as usize {
        libc::CAN_MTU => false,
        libc::CANFD_MTU => true,
        n => {
            return Err(std::io::Error::new(
                std::io::ErrorKind::InvalidData,
                format!("CAN frame read of {n} bytes: neither a can_frame (16) nor a canfd_frame (72)"),
            ))
        }
    };
    let (mut t_ns, mut dropped) = (None, None);
    // SAFETY: the CMSG_* walk stays inside msg_control as the kernel filled it.
    unsafe {
        let mut c = libc::CMSG_FIRSTHDR(&msg);
        while !c.is_null() {
            let h = &*c;
            if h.cmsg_level == libc::SOL_SOCKET && h.cmsg_type == libc::SCM_TIMESTAMPNS {
                let ts = std::ptr::read_unaligned(libc::CMSG_DATA(c) as *const libc::timespec);
                t_ns = Some(ts.tv_sec as u64 * 1_000_000_000 + ts.tv_nsec as u64);
            } else if h.cmsg_level == libc::SOL_SOCKET && h.cmsg_type == libc::SO_RXQ_OVFL {
                dropped = Some(std::ptr::read_unaligned(libc::CMSG_DATA(c) as *const u32));
            }
            c = libc::CMSG_NXTHDR(&msg, c);
        }
    }
    Ok((
        frame_from_raw(raw.can_id, raw.len, raw.flags, &raw.data, fd_frame),
        t_ns,
        dropped,
    ))
}

/// A frame from the kernel's fields: `can_id` with its flags, the length (`can_dlc` of a classic
/// frame, `len` of an FD one), the FD flags, the data. Bytes beyond the length are left zero.
fn frame_from_raw(id_field: u32, len: u8, flags: u8, data: &[u8; 64], fd_frame: bool) -> Frame {
    let kind = if id_field & CAN_ERR_FLAG != 0 {
        FrameKind::Error
    } else if id_field & CAN_RTR_FLAG != 0 && !fd_frame {
        FrameKind::Remote
    } else {
        FrameKind::Data
    };
    let extended = id_field & CAN_EFF_FLAG != 0 && kind != FrameKind::Error;
    let id = if kind == FrameKind::Error || extended {
        id_field & 0x1FFF_FFFF
    } else {
        id_field & 0x7FF
    };
    let fd = fd_frame && kind == FrameKind::Data;
    let len = len.min(if fd_frame { 64 } else { 8 });
    let mut frame = Frame {
        id,
        extended,
        kind,
        len,
        fd,
        brs: fd && flags as i32 & libc::CANFD_BRS != 0,
        esi: fd && flags as i32 & libc::CANFD_ESI != 0,
        ..Default::default()
    };
    // A remote frame's length is the one asked for; it carries no data.
    if kind != FrameKind::Remote {
        frame.data[..len as usize].copy_from_slice(&data[..len as usize]);
    }
    frame
}

/// The `can_id` field of a frame: the identifier with its format and kind flags.
fn id_field(f: &Frame) -> u32 {
    match f.kind {
        FrameKind::Error => f.id | CAN_ERR_FLAG,
        FrameKind::Remote => f.id | CAN_RTR_FLAG | if f.extended { CAN_EFF_FLAG } else { 0 },
        FrameKind::Data => f.id | if f.extended { CAN_EFF_FLAG } else { 0 },
    }
}

fn send_raw(fd: i32, f: &Frame) -> std::io::Result<()> {
    if f.fd {
        // SAFETY: canfd_frame is plain old data (integers and a byte array): all zeros is valid.
        let mut raw: libc::canfd_frame = unsafe { std::mem::zeroed() };
        raw.can_id = id_field(f);
        raw.len = f.len.min(64);
        raw.flags = (if f.brs { libc::CANFD_BRS } else { 0 } | if f.esi { libc::CANFD_ESI } else { 0 }) as u8;
        raw.data = f.data;
        let size = std::mem::size_of::<libc::canfd_frame>();
        // SAFETY: writes one fully initialised canfd_frame of `size` bytes.
        let n = unsafe { libc::write(fd, &raw as *const libc::canfd_frame as *const libc::c_void, size) };
        return written(n, size);
    }
    // SAFETY: can_frame is plain old data (integers and a byte array): all zeros is valid.
    let mut raw: libc::can_frame = unsafe { std::mem::zeroed() };
    raw.can_id = id_field(f);
    raw.can_dlc = f.len.min(8);
    raw.data.copy_from_slice(&f.data[..8]);
    let size = std::mem::size_of::<libc::can_frame>();
    // SAFETY: writes one fully initialised can_frame.
    let n = unsafe { libc::write(fd, &raw as *const libc::can_frame as *const libc::c_void, size) };
    written(n, size)
}

fn written(n: isize, size: usize) -> std::io::Result<()> {
    if n < 0 {
        Err(std::io::Error::last_os_error())
    } else if n as usize != size {
        Err(std::io::Error::new(
            std::io::ErrorKind::WriteZero,
            "short CAN frame write",
        ))
    } else {
        Ok(())
    }
}

impl FrameSource for SocketCan {
    async fn recv(&mut self) -> Result<Option<TimedFrame>, TransportError> {
        if let Some(source) = self.down_at_open.take() {
            return Err(TransportError::Io {
                iface: self.iface.clone(),
                context: "bind (the interface was down at the start)",
                source,
            });
        }
        let r = self
            .fd
            .async_io(Interest::READABLE, |s| recv_raw(s.as_raw_fd()))
            .await
            .map_err(|source| TransportError::Io {
                iface: self.iface.clone(),
                context: "recvmsg",
                source,
            })?;
        Ok(Some(self.account(r)))
    }

    fn try_recv(&mut self) -> Result<Option<TimedFrame>, TransportError> {
        self.try_read()
    }

    fn stats(&self) -> SourceStats {
        let mut s = self.stats;
        // SO_RXQ_OVFL stamps each frame with the drops counted when it was queued, so drops after
        // the last frame that fitted (a queue that stays full to the end of a flood) show only in
        // the socket's own counter.
        if let Some(d) = socket_drops(self.fd.as_raw_fd()) {
            s.dropped = s.dropped.max((s.dropped & !0xFFFF_FFFF) | d as u64);
        }
        let e = self.earlier;
        SourceStats {
            received: s.received + e.received,
            dropped: s.dropped + e.dropped,
            error_frames: s.error_frames + e.error_frames,
            missing_timestamps: s.missing_timestamps + e.missing_timestamps,
        }
    }

    /// A new socket on the same interface name (it may have been deleted and created again,
    /// with another index), with the receive buffer asked for before; an error while it is
    /// missing or down. The old socket is closed once the new one is bound.
    fn reopen(&mut self) -> Result<(), TransportError> {
        let fd = Self::bind(&self.iface, self.can_fd)?;
        self.earlier = self.stats();
        self.stats = SourceStats::default();
        self.fd = fd;
        if let Some((bytes, force)) = self.receive_buffer {
            if force {
                self.force_receive_buffer_once(bytes)?;
            } else {
                self.set_receive_buffer(bytes)?;
            }
        }
        Ok(())
    }
}

/// Bytes free for an unprivileged writer on the file system holding `dir` (`statvfs(3)`), or
/// None where it cannot be told. It lives here because this is the crate's one module allowed
/// unsafe code.
pub fn free_space(dir: &std::path::Path) -> Option<u64> {
    use std::os::unix::ffi::OsStrExt;
    let c = std::ffi::CString::new(dir.as_os_str().as_bytes()).ok()?;
    // SAFETY: statvfs is plain old data (integers): all zeros is valid.
    let mut st: libc::statvfs = unsafe { std::mem::zeroed() };
    // SAFETY: `c` is a NUL-terminated path alive for the call; `st` is a live, writable statvfs.
    let rc = unsafe { libc::statvfs(c.as_ptr(), &mut st) };
    (rc == 0).then(|| st.f_bavail as u64 * st.f_frsize as u64)
}

/// `SO_MEMINFO` (asm-generic/socket.h; libc does not name it): the socket's memory counters,
/// among them its total drops.
const SO_MEMINFO: libc::c_int = 55;

/// The socket's drop counter now (`SK_MEMINFO_DROPS`), if the kernel tells (Linux ≥ 4.12).
fn socket_drops(fd: std::os::fd::RawFd) -> Option<u32> {
    let mut info = [0u32; 16];
    let mut len = std::mem::size_of_val(&info) as libc::socklen_t;
    // SAFETY: a valid descriptor; the kernel writes at most `len` bytes into `info`.
    let rc = unsafe { libc::getsockopt(fd, libc::SOL_SOCKET, SO_MEMINFO, info.as_mut_ptr().cast(), &mut len) };
    let at = libc::SK_MEMINFO_DROPS as usize;
    (rc == 0 && len as usize >= (at + 1) * 4).then(|| info[at])
}

impl FrameSink for SocketCan {
    async fn send(&mut self, frame: &Frame) -> Result<(), TransportError> {
        if frame.fd && !self.can_fd {
            self.sink.failed += 1;
            return Err(TransportError::FdNotEnabled {
                iface: self.iface.clone(),
            });
        }
        let mut waited_us = 0u64;
        for attempt in 0..SEND_ATTEMPTS {
            match self
                .fd
                .async_io(Interest::WRITABLE, |s| send_raw(s.as_raw_fd(), frame))
                .await
            {
                Ok(()) => {
                    self.sink.sent += 1;
                    return Ok(());
                }
                Err(e) if e.raw_os_error() == Some(libc::ENOBUFS) => {
                    // vcan and many drivers answer ENOBUFS (not EAGAIN) when the queue is full,
                    // so readiness never fires: back off on a timer instead.
                    self.sink.retries += 1;
                    let backoff = (50u64 << attempt.min(7)).min(5_000);
                    waited_us += backoff;
                    tokio::time::sleep(std::time::Duration::from_micros(backoff)).await;
                }
                Err(source) => {
                    return Err(TransportError::Io {
                        iface: self.iface.clone(),
                        context: "write",
                        source,
                    })
                }
            }
        }
        self.sink.failed += 1;
        Err(TransportError::SendBufferFull {
            iface: self.iface.clone(),
            attempts: SEND_ATTEMPTS,
            waited_ms: waited_us / 1000,
        })
    }

    fn sink_stats(&self) -> SinkStats {
        self.sink
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn kernel_fields_become_frames() {
        let mut data = [0u8; 64];
        data[..12].copy_from_slice(&[1, 2, 3, 4, 5, 6, 7, 8, 9, 10, 11, 12]);
        data[20] = 0xFF; // beyond the length: not kept
        let f = frame_from_raw(
            0x18DA_F110 | CAN_EFF_FLAG,
            12,
            libc::CANFD_BRS as u8 | 0x04,
            &data,
            true,
        );
        assert_eq!(f, {
            let mut g = Frame::new_data(0x18DA_F110, true, true, &data[..12]).unwrap();
            g.brs = true;
            g
        });
        let c = frame_from_raw(0x123, 3, 0, &data, false);
        assert_eq!(c, Frame::data(0x123, &[1, 2, 3]).unwrap());
        let e = frame_from_raw(0x40 | CAN_ERR_FLAG, 8, 0, &[0; 64], false);
        assert_eq!(e, Frame::error(0x40, [0; 8]));
        let r = frame_from_raw(0x123 | CAN_RTR_FLAG, 4, 0, &data, false);
        assert!(r.kind == FrameKind::Remote && r.len == 4 && r.payload() == [0; 4]);
        assert_eq!(
            frame_from_raw(0x7FF, 200, 0, &data, true).len,
            64,
            "a length beyond 64 is clipped"
        );
        assert_eq!(id_field(&f), 0x18DA_F110 | CAN_EFF_FLAG);
    }
}
