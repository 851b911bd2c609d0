//! Linux SocketCAN transport on the `socketcan` crate's tokio sockets.
//!
//! * Kernel receive filters ([`Bus::set_filters`] → `CAN_RAW_FILTER`), kept across reopens.
//! * Receive timestamps from `SO_TIMESTAMPNS` (the kernel's arrival time); if the control message
//!   is missing the frame is stamped with the time it was read.
//! * Error frames are enabled for every class and come back from `recv` as [`Error::BusOff`],
//!   [`Error::Restarted`] or [`Error::ErrorFrame`].
//! * When the interface goes down or disappears (`ENETDOWN`, `ENODEV`, `ENXIO`), the socket is
//!   dropped and `recv` reports [`Error::LinkDown`] once; it then waits, checking the interface
//!   with a backoff from 50 ms to 2 s, and reopens it (same mode, same filters) once it is up
//!   again. `send` meanwhile fails fast with [`Error::LinkDown`].
//! * `ENOBUFS` on send (the interface's transmit queue is full) is [`Error::TxQueueFull`].

use std::io;
use std::time::{Duration, SystemTime};

use socketcan::id::FdFlags;
use socketcan::tokio::{CanFdSocket, CanSocket};
use socketcan::{
    CanAnyFrame, CanDataFrame, CanErrorFrame, CanFdFrame, CanFilter, CanFrame, CanRemoteFrame,
    EmbeddedFrame, SocketOptions,
};
use tokio::time::Instant;

use crate::{Bus, Error, ErrorFrame, Filter, Frame, Received, Timestamp};

/// Every error class (`CAN_ERR_MASK`).
const ERROR_CLASSES: u32 = 0x1FFF_FFFF;
/// First wait before checking a lost interface again.
const BACKOFF_MIN: Duration = Duration::from_millis(50);
/// Longest wait between checks of a lost interface.
const BACKOFF_MAX: Duration = Duration::from_secs(2);
/// `IFF_UP` in `/sys/class/net/<iface>/flags`.
const IFF_UP: u32 = 0x1;

#[derive(Debug)]
enum Socket {
    Classic(CanSocket),
    Fd(CanFdSocket),
}

impl Socket {
    fn open(iface: &str, fd: bool, filters: Option<&[Filter]>) -> io::Result<Socket> {
        let socket = if fd {
            Socket::Fd(CanFdSocket::open(iface)?)
        } else {
            Socket::Classic(CanSocket::open(iface)?)
        };
        socket.options(|s| s.set_recv_timestamp(true))?;
        socket.options(|s| s.set_error_filter(ERROR_CLASSES))?;
        if let Some(filters) = filters {
            socket.apply_filters(filters)?;
        }
        Ok(socket)
    }

    fn options<R>(&self, f: impl FnOnce(&dyn SocketOptionsObject) -> R) -> R {
        match self {
            Socket::Classic(socket) => f(socket),
            Socket::Fd(socket) => f(socket),
        }
    }

    fn apply_filters(&self, filters: &[Filter]) -> io::Result<()> {
        if filters.is_empty() {
            self.options(|s| s.set_filter_drop_all())
        } else {
            let filters: Vec<CanFilter> = filters
                .iter()
                .map(|filter| CanFilter::new(filter.id, filter.mask))
                .collect();
            self.options(|s| s.set_filters(&filters))
        }
    }
}

/// The few socket options used here, object-safe over both socket kinds.
trait SocketOptionsObject {
    fn set_recv_timestamp(&self, enable: bool) -> io::Result<()>;
    fn set_error_filter(&self, mask: u32) -> io::Result<()>;
    fn set_filter_drop_all(&self) -> io::Result<()>;
    fn set_filters(&self, filters: &[CanFilter]) -> io::Result<()>;
}

impl<T: SocketOptions> SocketOptionsObject for T {
    fn set_recv_timestamp(&self, enable: bool) -> io::Result<()> {
        SocketOptions::set_recv_timestamp(self, enable)
    }

    fn set_error_filter(&self, mask: u32) -> io::Result<()> {
        SocketOptions::set_error_filter(self, mask)
    }

    fn set_filter_drop_all(&self) -> io::Result<()> {
        SocketOptions::set_filter_drop_all(self)
    }

    fn set_filters(&self, filters: &[CanFilter]) -> io::Result<()> {
        SocketOptions::set_filters(self, filters)
    }
}

#[derive(Debug, Clone, Copy)]
struct Down {
    retry_at: Instant,
    backoff: Duration,
}

/// A SocketCAN interface as a [`Bus`].
///
/// Needs a tokio runtime with I/O and time enabled.
#[derive(Debug)]
pub struct SocketCanBus {
    iface: String,
    fd: bool,
    socket: Option<Socket>,
    filters: Option<Vec<Filter>>,
    down: Option<Down>,
    /// A link loss was reported and no frame has moved since: do not report it again.
    loss_reported: bool,
}

impl SocketCanBus {
    /// Opens `iface` (e.g. `vcan0`, `can0`); with `fd` the socket also carries CAN FD frames.
    ///
    /// # Errors
    ///
    /// [`Error::Io`] naming the interface if it cannot be opened (no such interface, no CAN
    /// support in the kernel, CAN FD refused); [`Error::Unsupported`] outside a tokio runtime.
    pub fn open(iface: &str, fd: bool) -> Result<Self, Error> {
        if tokio::runtime::Handle::try_current().is_err() {
            return Err(Error::Unsupported(
                "SocketCanBus::open needs a tokio runtime with I/O enabled",
            ));
        }
        let socket = Socket::open(iface, fd, None).map_err(|source| Error::Io {
            iface: iface.to_owned(),
            op: "open",
            source,
        })?;
        Ok(SocketCanBus {
            iface: iface.to_owned(),
            fd,
            socket: Some(socket),
            filters: None,
            down: None,
            loss_reported: false,
        })
    }

    /// Whether this socket carries CAN FD frames.
    pub fn is_fd(&self) -> bool {
        self.fd
    }

    /// Whether the interface is currently lost and being waited for.
    pub fn is_down(&self) -> bool {
        self.socket.is_none()
    }

    /// Drops the socket after a link loss; the error to report, unless already reported.
    fn lose_link(&mut self, source: io::Error) -> Option<Error> {
        self.socket = None;
        self.down = Some(Down {
            retry_at: Instant::now() + BACKOFF_MIN,
            backoff: BACKOFF_MIN,
        });
        if self.loss_reported {
            return None;
        }
        self.loss_reported = true;
        tracing::warn!(iface = %self.iface, error = %source, "CAN interface lost; will reopen it");
        Some(Error::LinkDown {
            iface: self.iface.clone(),
            source,
        })
    }

    /// Reopens the interface if it is due and up; whether a socket is available now.
    fn try_reopen(&mut self) -> bool {
        let Some(down) = self.down else {
            return self.socket.is_some();
        };
        let now = Instant::now();
        if now < down.retry_at {
            return false;
        }
        if interface_is_up(&self.iface) {
            match Socket::open(&self.iface, self.fd, self.filters.as_deref()) {
                Ok(socket) => {
                    tracing::info!(iface = %self.iface, "CAN interface reopened");
                    self.socket = Some(socket);
                    self.down = None;
                    return true;
                }
                Err(error) => {
                    tracing::debug!(iface = %self.iface, %error, "reopen failed");
                }
            }
        }
        let backoff = (down.backoff * 2).min(BACKOFF_MAX);
        self.down = Some(Down {
            retry_at: now + backoff,
            backoff,
        });
        false
    }

    fn io_error(&self, op: &'static str, source: io::Error) -> Error {
        Error::Io {
            iface: self.iface.clone(),
            op,
            source,
        }
    }
}

/// What a raw kernel frame becomes.
#[derive(Debug, PartialEq)]
enum Incoming {
    Frame(Frame),
    Error(ErrorFrame),
    /// Not representable (cannot happen with a well-behaved kernel); skipped.
    Malformed,
}

fn from_classic(frame: CanFrame) -> Incoming {
    match frame {
        CanFrame::Data(frame) => from_data(&frame),
        CanFrame::Remote(frame) => from_remote(&frame),
        CanFrame::Error(frame) => from_error(&frame),
    }
}

fn from_any(frame: CanAnyFrame) -> Incoming {
    match frame {
        CanAnyFrame::Normal(frame) => from_data(&frame),
        CanAnyFrame::Remote(frame) => from_remote(&frame),
        CanAnyFrame::Error(frame) => from_error(&frame),
        CanAnyFrame::Fd(frame) => {
            Frame::fd_with_flags(frame.id(), frame.data(), frame.is_brs(), frame.is_esi())
                .map_or(Incoming::Malformed, Incoming::Frame)
        }
    }
}

fn from_data(frame: &CanDataFrame) -> Incoming {
    <Frame as EmbeddedFrame>::new(frame.id(), frame.data())
        .map_or(Incoming::Malformed, Incoming::Frame)
}

fn from_remote(frame: &CanRemoteFrame) -> Incoming {
    <Frame as EmbeddedFrame>::new_remote(frame.id(), frame.dlc())
        .map_or(Incoming::Malformed, Incoming::Frame)
}

fn from_error(frame: &CanErrorFrame) -> Incoming {
    let mut data = [0; 8];
    let bytes = frame.data();
    let len = bytes.len().min(8);
    data[..len].copy_from_slice(&bytes[..len]);
    Incoming::Error(ErrorFrame {
        class: frame.error_bits(),
        data,
    })
}

fn to_classic(frame: &Frame) -> Option<CanFrame> {
    if frame.is_remote() {
        CanRemoteFrame::new_remote(frame.id(), frame.len()).map(CanFrame::Remote)
    } else {
        CanDataFrame::new(frame.id(), frame.data()).map(CanFrame::Data)
    }
}

fn to_fd(frame: &Frame) -> Option<CanFdFrame> {
    let mut flags = FdFlags::empty();
    if frame.brs() {
        flags |= FdFlags::BRS;
    }
    if frame.esi() {
        flags |= FdFlags::ESI;
    }
    CanFdFrame::with_flags(frame.id(), frame.data(), flags)
}

fn is_link_loss(error: &io::Error) -> bool {
    matches!(
        error.raw_os_error(),
        Some(libc::ENETDOWN | libc::ENODEV | libc::ENXIO)
    )
}

fn is_queue_full(error: &io::Error) -> bool {
    error.raw_os_error() == Some(libc::ENOBUFS)
}

/// Parses `/sys/class/net/<iface>/flags` (`0x1003\n`).
fn parse_flags(text: &str) -> Option<u32> {
    let text = text.trim();
    let hex = text
        .strip_prefix("0x")
        .or_else(|| text.strip_prefix("0X"))?;
    u32::from_str_radix(hex, 16).ok()
}

fn interface_is_up(iface: &str) -> bool {
    if iface.is_empty() || iface.contains('/') || iface.contains("..") {
        return false;
    }
    std::fs::read_to_string(format!("/sys/class/net/{iface}/flags"))
        .ok()
        .as_deref()
        .and_then(parse_flags)
        .is_some_and(|flags| flags & IFF_UP != 0)
}

impl Bus for SocketCanBus {
    async fn send(&mut self, frame: &Frame) -> Result<(), Error> {
        if self.socket.is_none() {
            self.try_reopen();
        }
        let result = match &self.socket {
            None => {
                return Err(Error::LinkDown {
                    iface: self.iface.clone(),
                    source: io::Error::from_raw_os_error(libc::ENETDOWN),
                });
            }
            Some(Socket::Classic(socket)) => {
                if frame.is_fd() {
                    return Err(Error::Unsupported("CAN FD frame on a classic CAN socket"));
                }
                let Some(raw) = to_classic(frame) else {
                    return Err(Error::Unsupported("frame not representable by SocketCAN"));
                };
                socket.write_frame(raw).await
            }
            Some(Socket::Fd(socket)) => {
                if frame.is_fd() {
                    let Some(raw) = to_fd(frame) else {
                        return Err(Error::Unsupported("frame not representable by SocketCAN"));
                    };
                    socket.write_frame(&raw).await
                } else {
                    let Some(raw) = to_classic(frame) else {
                        return Err(Error::Unsupported("frame not representable by SocketCAN"));
                    };
                    socket.write_frame(&raw).await
                }
            }
        };
        match result {
            Ok(()) => {
                self.loss_reported = false;
                Ok(())
            }
            Err(error) if is_queue_full(&error) => Err(Error::TxQueueFull),
            Err(error) if is_link_loss(&error) => {
                let iface = self.iface.clone();
                Err(self.lose_link(error).unwrap_or_else(|| Error::LinkDown {
                    iface,
                    source: io::Error::from_raw_os_error(libc::ENETDOWN),
                }))
            }
            Err(error) => Err(self.io_error("send", error)),
        }
    }

    async fn recv(&mut self) -> Result<Received, Error> {
        loop {
            if self.socket.is_none() {
                let down = *self.down.get_or_insert(Down {
                    retry_at: Instant::now() + BACKOFF_MIN,
                    backoff: BACKOFF_MIN,
                });
                tokio::time::sleep_until(down.retry_at).await;
                self.try_reopen();
                continue;
            }
            let result = match &self.socket {
                None => continue,
                Some(Socket::Classic(socket)) => socket
                    .read_frame_with_timestamps()
                    .await
                    .map(|(frame, stamps)| (from_classic(frame), stamps.socket)),
                Some(Socket::Fd(socket)) => socket
                    .read_frame_with_timestamps()
                    .await
                    .map(|(frame, stamps)| (from_any(frame), stamps.socket)),
            };
            match result {
                Ok((Incoming::Frame(frame), stamp)) => {
                    self.loss_reported = false;
                    let timestamp =
                        Timestamp::from_system_time(stamp.unwrap_or_else(SystemTime::now));
                    return Ok(Received { frame, timestamp });
                }
                Ok((Incoming::Error(error), _)) => return Err(error.into_error()),
                Ok((Incoming::Malformed, _)) => {
                    tracing::warn!(iface = %self.iface, "skipped a frame SocketCAN could not represent");
                }
                Err(error) if is_link_loss(&error) => {
                    if let Some(report) = self.lose_link(error) {
                        return Err(report);
                    }
                }
                Err(error) => return Err(self.io_error("recv", error)),
            }
        }
    }

    fn set_filters(&mut self, filters: &[Filter]) -> Result<(), Error> {
        self.filters = Some(filters.to_vec());
        if let Some(socket) = &self.socket {
            socket
                .apply_filters(filters)
                .map_err(|source| self.io_error("set filters", source))?;
        }
        Ok(())
    }

    fn name(&self) -> &str {
        &self.iface
    }

    fn now(&self) -> Timestamp {
        Timestamp::now()
    }
}

#[cfg(test)]
mod test {
    use super::*;
    use embedded_can::{ExtendedId, StandardId};

    fn sid(raw: u16) -> StandardId {
        StandardId::new(raw).unwrap()
    }

    #[test]
    fn classic_frames_round_trip_through_socketcan_types() {
        let frames = [
            <Frame as EmbeddedFrame>::new(sid(0x181), &[1, 2, 3, 4, 5, 6]).unwrap(),
            <Frame as EmbeddedFrame>::new(ExtendedId::new(0x1234_5678).unwrap(), &[]).unwrap(),
            <Frame as EmbeddedFrame>::new_remote(sid(0x701), 1).unwrap(),
        ];
        for frame in frames {
            let raw = to_classic(&frame).unwrap();
            assert_eq!(from_classic(raw), Incoming::Frame(frame));
            assert_eq!(from_any(CanAnyFrame::from(raw)), Incoming::Frame(frame));
        }
    }

    #[test]
    fn fd_frames_round_trip_with_flags() {
        for (brs, esi) in [(false, false), (true, false), (false, true), (true, true)] {
            let frame = Frame::fd_with_flags(sid(0x10), &[9; 20], brs, esi).unwrap();
            let raw = to_fd(&frame).unwrap();
            assert_eq!(raw.is_brs(), brs);
            assert_eq!(from_any(CanAnyFrame::Fd(raw)), Incoming::Frame(frame));
        }
    }

    #[test]
    fn error_frames_become_error_reports() {
        let raw = CanErrorFrame::new_error(0x0040, &[0, 0, 0, 0, 0, 0, 0, 0]).unwrap();
        let Incoming::Error(error) = from_error(&raw) else {
            panic!("not an error");
        };
        assert_eq!(error.class, ErrorFrame::BUS_OFF);
        assert!(matches!(error.into_error(), Error::BusOff));
        let raw = CanErrorFrame::new_error(0x0204, &[0, 0x08, 0, 0, 0, 0, 97, 0]).unwrap();
        let Incoming::Error(error) = from_classic(CanFrame::Error(raw)) else {
            panic!("not an error");
        };
        assert_eq!(error.error_counters(), Some((97, 0)));
        assert_eq!(
            error.controller_problems(),
            Some(ErrorFrame::CTRL_TX_WARNING)
        );
    }

    #[test]
    fn errno_classes() {
        for errno in [libc::ENETDOWN, libc::ENODEV, libc::ENXIO] {
            assert!(is_link_loss(&io::Error::from_raw_os_error(errno)));
        }
        assert!(!is_link_loss(&io::Error::from_raw_os_error(libc::EAGAIN)));
        assert!(is_queue_full(&io::Error::from_raw_os_error(libc::ENOBUFS)));
    }

    #[test]
    fn sysfs_flags() {
        assert_eq!(parse_flags("0xc1\n"), Some(0xC1));
        assert_eq!(parse_flags("0x80"), Some(0x80));
        assert_eq!(parse_flags("up"), None);
        assert!(!interface_is_up("../etc"));
        assert!(!interface_is_up("no-such-interface0"));
        // The loopback device exists and is up on any machine that runs these tests.
        if std::path::Path::new("/sys/class/net/lo/flags").exists() {
            assert!(interface_is_up("lo"));
        }
    }

    #[test]
    fn open_fails_with_a_named_error_not_a_panic() {
        assert!(matches!(
            SocketCanBus::open("vcan0", false),
            Err(Error::Unsupported(_))
        ));
        let runtime = tokio::runtime::Builder::new_current_thread()
            .enable_all()
            .build()
            .unwrap();
        runtime.block_on(async {
            // No such interface (and on kernels without AF_CAN, no CAN at all): an I/O error
            // naming the interface and the operation.
            match SocketCanBus::open("nosuchcan7", true) {
                Err(Error::Io { iface, op, .. }) => {
                    assert_eq!((iface.as_str(), op), ("nosuchcan7", "open"));
                }
                other => panic!("expected an open error, got {other:?}"),
            }
        });
    }
}
