//! Transport errors and CAN error reports.

use core::fmt;

/// Everything a transport can report.
///
/// Bus errors, bus-off and a lost interface are reported here, never as panics. Only
/// [`Error::Closed`] means the transport is gone for good ([`Error::is_fatal`]); after any other
/// error the next `send`/`recv` may succeed.
#[derive(Debug, thiserror::Error)]
#[non_exhaustive]
pub enum Error {
    /// An operating-system error on the interface.
    #[error("{iface}: {op}: {source}")]
    Io {
        /// The interface, e.g. `vcan0`.
        iface: String,
        /// What was being done: `open`, `send`, `recv`, `set filters`, ...
        op: &'static str,
        /// The OS error.
        #[source]
        source: std::io::Error,
    },
    /// The interface went down or disappeared; it is being reopened in the background.
    #[error("{iface}: interface down ({source}); reopening when it is back")]
    LinkDown {
        /// The interface.
        iface: String,
        /// The OS error that revealed it (`ENETDOWN`, `ENODEV`, ...).
        #[source]
        source: std::io::Error,
    },
    /// The CAN controller went bus-off: it neither sends nor receives until restarted.
    #[error("bus off")]
    BusOff,
    /// The CAN controller restarted after bus-off and takes part in traffic again.
    #[error("CAN controller restarted")]
    Restarted,
    /// An error frame other than bus-off or restart (error counters, protocol violation, ...).
    #[error("CAN error frame: {0}")]
    ErrorFrame(ErrorFrame),
    /// The transmit queue is full (`ENOBUFS`); the frame was not sent.
    #[error("transmit queue full, frame not sent")]
    TxQueueFull,
    /// The frame cannot travel on this bus (e.g. a CAN FD frame on a classic CAN bus).
    #[error("unsupported: {0}")]
    Unsupported(&'static str),
    /// The transport was shut down.
    #[error("bus closed")]
    Closed,
}

impl Error {
    /// Whether the transport is unusable from now on.
    pub fn is_fatal(&self) -> bool {
        matches!(self, Error::Closed)
    }
}

/// A SocketCAN error frame: its error class bits and its eight data bytes.
///
/// The layout is the kernel's `linux/can/error.h`: the class is the `can_id` without
/// `CAN_ERR_FLAG`, `data[1]` holds controller problems, `data[2..4]` the protocol violation
/// type and location, `data[6..8]` the TX/RX error counters.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub struct ErrorFrame {
    /// Error class bits (`CAN_ERR_*`).
    pub class: u32,
    /// Error detail bytes.
    pub data: [u8; 8],
}

impl ErrorFrame {
    /// TX timeout (by the netdevice driver).
    pub const TX_TIMEOUT: u32 = 0x0001;
    /// Lost arbitration; `data[0]` is the bit.
    pub const LOST_ARBITRATION: u32 = 0x0002;
    /// Controller problems; `data[1]`.
    pub const CONTROLLER: u32 = 0x0004;
    /// Protocol violation; `data[2]`, `data[3]`.
    pub const PROTOCOL: u32 = 0x0008;
    /// Transceiver status; `data[4]`.
    pub const TRANSCEIVER: u32 = 0x0010;
    /// No ACK on transmission.
    pub const NO_ACK: u32 = 0x0020;
    /// Bus off.
    pub const BUS_OFF: u32 = 0x0040;
    /// Bus error (may flood).
    pub const BUS_ERROR: u32 = 0x0080;
    /// Controller restarted.
    pub const RESTARTED: u32 = 0x0100;
    /// Error counters in `data[6]`, `data[7]`.
    pub const COUNTERS: u32 = 0x0200;

    /// Controller problem: error warning (counter ≥ 96) on receive.
    pub const CTRL_RX_WARNING: u8 = 0x04;
    /// Controller problem: error warning on transmit.
    pub const CTRL_TX_WARNING: u8 = 0x08;
    /// Controller problem: error passive (counter ≥ 128) on receive.
    pub const CTRL_RX_PASSIVE: u8 = 0x10;
    /// Controller problem: error passive on transmit.
    pub const CTRL_TX_PASSIVE: u8 = 0x20;
    /// Controller problem: back to error active.
    pub const CTRL_ACTIVE: u8 = 0x40;

    const NAMES: [(u32, &'static str); 10] = [
        (Self::TX_TIMEOUT, "tx timeout"),
        (Self::LOST_ARBITRATION, "lost arbitration"),
        (Self::CONTROLLER, "controller problem"),
        (Self::PROTOCOL, "protocol violation"),
        (Self::TRANSCEIVER, "transceiver"),
        (Self::NO_ACK, "no ack"),
        (Self::BUS_OFF, "bus off"),
        (Self::BUS_ERROR, "bus error"),
        (Self::RESTARTED, "restarted"),
        (Self::COUNTERS, "error counters"),
    ];

    /// Whether the class bits include all of `class`.
    pub fn has(&self, class: u32) -> bool {
        self.class & class == class
    }

    /// The controller problem byte, if the frame reports one.
    pub fn controller_problems(&self) -> Option<u8> {
        self.has(Self::CONTROLLER).then_some(self.data[1])
    }

    /// The transmit and receive error counters, if the frame carries them.
    pub fn error_counters(&self) -> Option<(u8, u8)> {
        self.has(Self::COUNTERS)
            .then_some((self.data[6], self.data[7]))
    }

    /// The transport error this frame stands for: bus-off and restart get their own variants.
    pub fn into_error(self) -> Error {
        if self.has(Self::BUS_OFF) {
            Error::BusOff
        } else if self.has(Self::RESTARTED) {
            Error::Restarted
        } else {
            Error::ErrorFrame(self)
        }
    }
}

impl fmt::Display for ErrorFrame {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        let mut first = true;
        for (bit, name) in Self::NAMES {
            if self.class & bit != 0 {
                if !first {
                    f.write_str(", ")?;
                }
                f.write_str(name)?;
                first = false;
            }
        }
        if first {
            write!(f, "class {:#x}", self.class)?;
        }
        if let Some(problems) = self.controller_problems() {
            write!(f, " (controller {problems:#04x})")?;
        }
        if let Some((tx, rx)) = self.error_counters() {
            write!(f, " (tx errors {tx}, rx errors {rx})")?;
        }
        Ok(())
    }
}

#[cfg(test)]
mod test {
    use super::*;

    #[test]
    fn error_frames_map_to_errors() {
        let bus_off = ErrorFrame {
            class: ErrorFrame::BUS_OFF | ErrorFrame::CONTROLLER,
            data: [0; 8],
        };
        assert!(matches!(bus_off.into_error(), Error::BusOff));
        let restarted = ErrorFrame {
            class: ErrorFrame::RESTARTED,
            data: [0; 8],
        };
        assert!(matches!(restarted.into_error(), Error::Restarted));
        let passive = ErrorFrame {
            class: ErrorFrame::CONTROLLER | ErrorFrame::COUNTERS,
            data: [0, ErrorFrame::CTRL_TX_PASSIVE, 0, 0, 0, 0, 130, 4],
        };
        assert_eq!(passive.error_counters(), Some((130, 4)));
        assert_eq!(
            passive.to_string(),
            "controller problem, error counters (controller 0x20) (tx errors 130, rx errors 4)"
        );
        assert!(matches!(passive.into_error(), Error::ErrorFrame(_)));
    }

    #[test]
    fn only_closed_is_fatal() {
        assert!(Error::Closed.is_fatal());
        assert!(!Error::BusOff.is_fatal());
        assert!(!Error::TxQueueFull.is_fatal());
    }
}
