//! A node served on fresh simulated buses, for the emulators' tests: the test plays the other
//! nodes through its own port on each bus, under tokio's paused clock.

use std::time::Duration;

use bus::sim::{SimBus, SimConfig, SimPort};
use bus::{Bus, Frame, Received};
use embedded_can::{Frame as _, StandardId};
use tokio::sync::oneshot;
use tokio::task::JoinHandle;
use tokio::time::{Instant, timeout};

use crate::{Node, RunError, ServeSummary, TruthSource, serve};

/// A classic frame with a standard identifier.
///
/// # Panics
/// `id` above 0x7FF or more than 8 bytes: a broken test.
pub fn classic(id: u16, data: &[u8]) -> Frame {
    Frame::new(StandardId::new(id).expect("an 11-bit identifier"), data).expect("0..=8 bytes")
}

/// The drive command of cycle `k` (from 1) of a scripted controller, as RPDO1 of the default
/// catalogue (controlword, target velocity in µm/s): the CiA 402 enable sequence (shutdown,
/// switch on, enable operation) in the first three cycles, 0.1 m/s from the sixth.
pub fn scripted_command(k: u32) -> Frame {
    let controlword: u16 = match k {
        0 | 1 => 0x06,
        2 => 0x07,
        _ => 0x0F,
    };
    let target_um_s: i32 = if k > 5 { 100_000 } else { 0 };
    let mut rpdo = controlword.to_le_bytes().to_vec();
    rpdo.extend_from_slice(&target_um_s.to_le_bytes());
    classic(0x201, &rpdo)
}

/// A served node and the test's ports.
pub struct SimRig<R> {
    /// The test's port on the control bus (the controller's place).
    pub master: SimPort,
    /// The test's port on the plant link (the other emulator's place).
    pub plant_link: SimPort,
    /// When the node started.
    pub start: Instant,
    stop: Option<oneshot::Sender<()>>,
    task: JoinHandle<Result<ServeSummary<R>, RunError>>,
}

impl<R: Send + 'static> SimRig<R> {
    /// Serve `node` with `truth` on a 1 Mbit/s control bus `vcan0` and an ideal CAN FD plant
    /// link `vcan1`, in a task of its own.
    pub fn start<N>(node: N, truth: TruthSource) -> SimRig<R>
    where
        N: Node<Report = R> + Send + 'static,
    {
        let control = SimBus::new(SimConfig::classic("vcan0", 1_000_000));
        let plant_link = SimBus::new(SimConfig::ideal_fd("vcan1"));
        let master = control.port("test");
        let test_plant = plant_link.port("test");
        let (stop, stopped) = oneshot::channel::<()>();
        let shutdown = async {
            let _ = stopped.await;
        };
        let task = tokio::spawn(serve(
            node,
            control.port("node"),
            plant_link.port("node"),
            truth,
            shutdown,
        ));
        SimRig {
            master,
            plant_link: test_plant,
            start: Instant::now(),
            stop: Some(stop),
            task,
        }
    }

    /// Receive control-bus frames until `want` matches one, within `within`.
    ///
    /// # Panics
    /// None matches in time, or the bus is closed.
    pub async fn expect(&mut self, within: Duration, want: impl Fn(&Frame) -> bool) -> Received {
        let deadline = Instant::now() + within;
        loop {
            let rx = timeout(deadline - Instant::now(), self.master.recv())
                .await
                .expect("a matching frame within the deadline")
                .expect("bus open");
            if want(&rx.frame) {
                return rx;
            }
        }
    }

    /// Send a classic frame on the control bus.
    ///
    /// # Panics
    /// The bus refuses it.
    pub async fn send(&mut self, id: u16, data: &[u8]) {
        self.master.send(&classic(id, data)).await.expect("sent");
    }

    /// Ask the node to stop, as SIGINT would; its last words still come.
    pub fn request_stop(&mut self) {
        if let Some(stop) = self.stop.take() {
            let _ = stop.send(());
        }
    }

    /// Stop the node and return its summary.
    ///
    /// # Panics
    /// It does not stop within 1 s or stops with an error.
    pub async fn stop(mut self) -> ServeSummary<R> {
        self.request_stop();
        timeout(Duration::from_secs(1), self.task)
            .await
            .expect("the node stops within 1 s")
            .expect("the task ran")
            .expect("a clean stop")
    }
}
