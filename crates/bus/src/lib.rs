//! CAN transports of the pendulum rig: one async trait, two implementations.
//!
//! * [`Bus`] — what every node loop is written against: `send`, cancel-safe `recv` with a receive
//!   timestamp, kernel-style `set_filters`, `name`.
//! * [`socketcan::SocketCanBus`] (Linux) — SocketCAN through the `socketcan` crate's tokio
//!   sockets: kernel receive filters, `SO_TIMESTAMPNS` receive timestamps, error frames reported
//!   as [`Error`]s, and reopening after the interface goes down and up.
//! * [`sim::SimBus`] — an in-process bus with bit timing, arbitration by identifier, fault
//!   injection and bit-for-bit determinism under tokio's paused clock.
//! * [`candump::CandumpWriter`] — `candump -l` log lines, for recordings of either.
//!
//! This crate moves frames and nothing else: it never interprets CANopen, never reads a clock
//! outside a transport's own timestamping, and never panics on what arrives from a bus.

#![deny(unsafe_code)]

pub mod candump;
mod error;
mod filter;
mod frame;
pub mod gated;
pub mod sim;
#[cfg(target_os = "linux")]
pub mod socketcan;

use core::future::Future;

pub use error::{Error, ErrorFrame};
pub use filter::Filter;
pub use frame::{
    CLASSIC_MAX_LEN, EFF_FLAG, EFF_MASK, ERR_FLAG, FD_MAX_LEN, Frame, RTR_FLAG, Received, SFF_MASK,
    Timestamp,
};
pub use protocol::bits::Stuffing;

/// An async CAN transport: one node's connection to one bus.
///
/// Both futures are meant for `tokio::select!` next to timers. `recv` is cancel-safe: dropping
/// it before it completes loses no frame. `send` either queues the frame or fails; it does not
/// wait for the frame to reach the wire.
pub trait Bus: Send {
    /// Queues `frame` for transmission.
    ///
    /// # Errors
    ///
    /// [`Error::TxQueueFull`] when the transmit queue is full, [`Error::BusOff`] or
    /// [`Error::LinkDown`] while the bus cannot carry frames, [`Error::Unsupported`] for a
    /// frame the bus cannot carry, [`Error::Closed`] once the transport is gone.
    fn send(&mut self, frame: &Frame) -> impl Future<Output = Result<(), Error>> + Send;

    /// Queues `frame` as sent at `at`, an instant of this transport's clock ([`Bus::now`]) that
    /// has already passed: for a sender that computes several frames of past instants at once
    /// (the drive emulator's physics steps on the plant link) and wants each stamped with its own
    /// instant.
    ///
    /// Only a transport whose [`Bus::can_send_at`] is true honours `at`; any other sends now,
    /// as [`Bus::send`] (SocketCAN: the kernel stamps every frame on reception).
    ///
    /// # Errors
    ///
    /// As [`Bus::send`].
    fn send_at(
        &mut self,
        frame: &Frame,
        at: Timestamp,
    ) -> impl Future<Output = Result<(), Error>> + Send {
        let _ = at;
        self.send(frame)
    }

    /// Whether [`Bus::send_at`] stamps frames with the instant it is given.
    fn can_send_at(&self) -> bool {
        false
    }

    /// The next received frame with its receive timestamp.
    ///
    /// Frames the sender itself sent are not received. Bus events (bus-off, restart, error
    /// frames, a lost interface) come back as errors; the next call goes on receiving.
    ///
    /// # Errors
    ///
    /// Bus events as above; [`Error::Closed`] once the transport is gone ([`Error::is_fatal`]).
    fn recv(&mut self) -> impl Future<Output = Result<Received, Error>> + Send;

    /// What [`Bus::recv`] would return at once, if anything: `None` when nothing is waiting.
    /// For draining what has arrived without waiting for more.
    ///
    /// The default polls `recv` once (with the task's waker, so a later frame still wakes the
    /// task); a transport with a cheaper look at its queue overrides it.
    fn recv_if_ready(&mut self) -> impl Future<Output = Option<Result<Received, Error>>> + Send {
        async {
            let mut recv = std::pin::pin!(self.recv());
            std::future::poll_fn(|cx| match recv.as_mut().poll(cx) {
                std::task::Poll::Ready(item) => std::task::Poll::Ready(Some(item)),
                std::task::Poll::Pending => std::task::Poll::Ready(None),
            })
            .await
        }
    }

    /// Replaces the receive filters: a frame is received if it matches any of them; an empty
    /// slice receives nothing. Before the first call everything is received.
    ///
    /// # Errors
    ///
    /// [`Error::Io`] if the kernel refuses the filters.
    fn set_filters(&mut self, filters: &[Filter]) -> Result<(), Error>;

    /// The name of this connection (interface or port name), for logs and error messages.
    fn name(&self) -> &str;

    /// The transport's current time, in the clock of its receive timestamps.
    ///
    /// SocketCAN: the wall clock. Simulated bus: the virtual time at which a frame sent now
    /// would be queued — never earlier than the last frame this port received, so
    /// `bus.now().saturating_since(rx.timestamp)` is a node's reaction time even though tokio's
    /// paused clock only moves in whole milliseconds.
    fn now(&self) -> Timestamp;
}

/// Either transport, chosen at run time (`controller run` vs `controller sim`).
///
/// [`Bus`] is not object-safe (its methods return `impl Future`), so programs that pick the
/// transport from the command line use this enum instead of `Box<dyn Bus>`.
#[derive(Debug)]
#[non_exhaustive]
pub enum AnyBus {
    /// A port of the simulated bus.
    Sim(sim::SimPort),
    /// A SocketCAN interface.
    #[cfg(target_os = "linux")]
    SocketCan(socketcan::SocketCanBus),
}

impl From<sim::SimPort> for AnyBus {
    fn from(port: sim::SimPort) -> Self {
        AnyBus::Sim(port)
    }
}

#[cfg(target_os = "linux")]
impl From<socketcan::SocketCanBus> for AnyBus {
    fn from(bus: socketcan::SocketCanBus) -> Self {
        AnyBus::SocketCan(bus)
    }
}

impl Bus for AnyBus {
    async fn send(&mut self, frame: &Frame) -> Result<(), Error> {
        match self {
            AnyBus::Sim(bus) => bus.send(frame).await,
            #[cfg(target_os = "linux")]
            AnyBus::SocketCan(bus) => bus.send(frame).await,
        }
    }

    async fn send_at(&mut self, frame: &Frame, at: Timestamp) -> Result<(), Error> {
        match self {
            AnyBus::Sim(bus) => bus.send_at(frame, at).await,
            #[cfg(target_os = "linux")]
            AnyBus::SocketCan(bus) => bus.send_at(frame, at).await,
        }
    }

    fn can_send_at(&self) -> bool {
        match self {
            AnyBus::Sim(bus) => bus.can_send_at(),
            #[cfg(target_os = "linux")]
            AnyBus::SocketCan(bus) => bus.can_send_at(),
        }
    }

    async fn recv(&mut self) -> Result<Received, Error> {
        match self {
            AnyBus::Sim(bus) => bus.recv().await,
            #[cfg(target_os = "linux")]
            AnyBus::SocketCan(bus) => bus.recv().await,
        }
    }

    async fn recv_if_ready(&mut self) -> Option<Result<Received, Error>> {
        match self {
            AnyBus::Sim(bus) => bus.recv_if_ready().await,
            #[cfg(target_os = "linux")]
            AnyBus::SocketCan(bus) => bus.recv_if_ready().await,
        }
    }

    fn set_filters(&mut self, filters: &[Filter]) -> Result<(), Error> {
        match self {
            AnyBus::Sim(bus) => bus.set_filters(filters),
            #[cfg(target_os = "linux")]
            AnyBus::SocketCan(bus) => bus.set_filters(filters),
        }
    }

    fn name(&self) -> &str {
        match self {
            AnyBus::Sim(bus) => bus.name(),
            #[cfg(target_os = "linux")]
            AnyBus::SocketCan(bus) => bus.name(),
        }
    }

    fn now(&self) -> Timestamp {
        match self {
            AnyBus::Sim(bus) => bus.now(),
            #[cfg(target_os = "linux")]
            AnyBus::SocketCan(bus) => bus.now(),
        }
    }
}

impl<B: Bus + ?Sized> Bus for &mut B {
    fn send(&mut self, frame: &Frame) -> impl Future<Output = Result<(), Error>> + Send {
        (**self).send(frame)
    }

    fn send_at(
        &mut self,
        frame: &Frame,
        at: Timestamp,
    ) -> impl Future<Output = Result<(), Error>> + Send {
        (**self).send_at(frame, at)
    }

    fn can_send_at(&self) -> bool {
        (**self).can_send_at()
    }

    fn recv(&mut self) -> impl Future<Output = Result<Received, Error>> + Send {
        (**self).recv()
    }

    fn recv_if_ready(&mut self) -> impl Future<Output = Option<Result<Received, Error>>> + Send {
        (**self).recv_if_ready()
    }

    fn set_filters(&mut self, filters: &[Filter]) -> Result<(), Error> {
        (**self).set_filters(filters)
    }

    fn name(&self) -> &str {
        (**self).name()
    }

    fn now(&self) -> Timestamp {
        (**self).now()
    }
}
