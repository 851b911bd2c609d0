//! The floor the controller's loop is measured against: the least a loop on a blocking raw
//! CAN socket must do per cycle — send SYNC on the clock, wait for both encoders' positions,
//! decode them, multiply the state by a gain row, encode the drive's command and send it.
//! No runtime, no estimator, no supervision, no telemetry.
//!
//! ```text
//! floor-loop --iface vcan0 --seconds S [--period-ms 10]
//! ```
//!
//! It starts every node (NMT) so the encoders answer SYNC, and never enables the drive: the
//! commands go out in the controller's layout (controlword and target velocity) with
//! controlword 0 (disable voltage), which enables nothing. The timing is read from candump, as
//! the controller's is.

use std::time::{Duration, Instant};

use socketcan::{CanFrame, CanSocket, EmbeddedFrame, Socket, StandardId};

const SYNC: u16 = 0x080;
const CART: u16 = 0x182;
const PENDULUM: u16 = 0x183;
const COMMAND: u16 = 0x201;

fn frame(id: u16, data: &[u8]) -> CanFrame {
    CanFrame::new(StandardId::new(id).expect("11-bit identifier"), data).expect("≤ 8 bytes")
}

fn main() {
    let mut iface = "vcan0".to_owned();
    let mut seconds = 10.0_f64;
    let mut period_ms = 10_u64;
    let mut args = std::env::args().skip(1);
    while let Some(arg) = args.next() {
        let mut value = || args.next().unwrap_or_else(|| panic!("{arg} needs a value"));
        match arg.as_str() {
            "--iface" => iface = value(),
            "--seconds" => seconds = value().parse().expect("--seconds S"),
            "--period-ms" => period_ms = value().parse().expect("--period-ms N"),
            other => panic!("unknown argument {other}"),
        }
    }
    let socket = CanSocket::open(&iface).unwrap_or_else(|e| panic!("{iface}: {e}"));
    socket
        .set_read_timeout(Duration::from_millis(period_ms))
        .expect("read timeout");
    socket
        .write_frame(&frame(0x000, &[0x01, 0x00]))
        .expect("NMT start");
    std::thread::sleep(Duration::from_millis(200));

    // Document 000's DLQR row, in the catalogue's units (10 µm and 4096 counts per turn).
    let gain = [3.16_f64, 4.1, -38.0, -6.9];
    let (m_per_count, rad_per_count) = (10e-6, std::f64::consts::TAU / 4096.0);
    let period = Duration::from_millis(period_ms);
    let dt = period.as_secs_f64();
    let (mut last_x, mut last_phi) = (0.0_f64, 0.0_f64);
    let (mut cycles, mut incomplete) = (0_u64, 0_u64);
    let start = Instant::now();
    let mut next = start;
    while start.elapsed().as_secs_f64() < seconds {
        next += period;
        if let Some(wait) = next.checked_duration_since(Instant::now()) {
            std::thread::sleep(wait);
        }
        socket.write_frame(&frame(SYNC, &[])).expect("SYNC");
        let (mut cart, mut pendulum) = (None, None);
        while cart.is_none() || pendulum.is_none() {
            let Ok(rx) = socket.read_frame() else {
                break;
            };
            let Some(id) = (match rx.id() {
                socketcan::Id::Standard(id) => Some(id.as_raw()),
                socketcan::Id::Extended(_) => None,
            }) else {
                continue;
            };
            let data = rx.data();
            if data.len() < 4 {
                continue;
            }
            let value = i32::from_le_bytes([data[0], data[1], data[2], data[3]]);
            match id {
                CART => cart = Some(f64::from(value) * m_per_count),
                PENDULUM => pendulum = Some(f64::from(value) * rad_per_count),
                _ => {}
            }
        }
        let (Some(x), Some(phi)) = (cart, pendulum) else {
            incomplete += 1;
            continue;
        };
        let state = [x, (x - last_x) / dt, phi, (phi - last_phi) / dt];
        (last_x, last_phi) = (x, phi);
        let u: f64 = -gain.iter().zip(state).map(|(k, s)| k * s).sum::<f64>();
        let target_um_s = (u.clamp(-10.0, 10.0) * 1e6) as i32;
        let mut data = [0_u8; 6];
        // Controlword 0 (disable voltage): a command's layout, never a step towards enabling.
        data[..2].copy_from_slice(&0_u16.to_le_bytes());
        data[2..].copy_from_slice(&target_um_s.to_le_bytes());
        socket.write_frame(&frame(COMMAND, &data)).expect("command");
        cycles += 1;
    }
    println!("floor-loop: {cycles} cycles, {incomplete} without both encoders");
}
