//! The encoder pair as the controller sees it: frames in, frames out, no kernel, no clock.

use std::f64::consts::{PI, TAU};
use std::time::Duration;

use embedded_can::Frame;
use emulator::NodeOutput;
use encoder_emulator::{Emulator, Setup};
use protocol::frame::{TestFrame, classic, frame_cob_id};
use protocol::id::CobId;
use protocol::od::ObjectAddr;
use protocol::plant_link::PlantState;
use rig::{Config, EncoderRole, SensorFault};

/// The emulator's calls with the frames they produced as the result.
trait Calls {
    fn boot_frames(&mut self, now: Duration) -> Vec<TestFrame>;
    fn control(&mut self, now: Duration, frame: &TestFrame) -> Vec<TestFrame>;
    fn poll_frames(&mut self, now: Duration) -> Vec<TestFrame>;
}

impl Calls for Emulator {
    fn boot_frames(&mut self, now: Duration) -> Vec<TestFrame> {
        let mut out = NodeOutput::default();
        self.boot(now, &mut out);
        out.control
    }

    fn control(&mut self, now: Duration, frame: &TestFrame) -> Vec<TestFrame> {
        let mut out = NodeOutput::default();
        self.handle_control(now, frame, &mut out);
        out.control
    }

    fn poll_frames(&mut self, now: Duration) -> Vec<TestFrame> {
        let mut out = NodeOutput::default();
        self.poll(now, &mut out);
        out.control
    }
}

fn ms(v: u64) -> Duration {
    Duration::from_millis(v)
}

fn us(v: u64) -> Duration {
    Duration::from_micros(v)
}

fn frame(id: u16, data: &[u8]) -> TestFrame {
    classic(CobId::new(id).unwrap(), data)
}

fn setup_with(edit: impl FnOnce(&mut Config)) -> Setup {
    let mut config = Config::default();
    edit(&mut config);
    Setup::from_config(&config).unwrap()
}

fn state(x: f64, v: f64, phi: f64, omega: f64) -> PlantState {
    PlantState {
        time_s: 0.0,
        position: [x, phi],
        velocity: [v, omega],
        acceleration: [0.0; 2],
        command: 0.0,
        flags: 0,
        stamp_ns: 0,
    }
}

/// A booted, operational pair whose power-on state is `x0`, `phi0` (received at 0).
fn operational(setup: &Setup, x0: f64, phi0: f64) -> Emulator {
    let mut emu = Emulator::new(setup);
    let boot: Vec<TestFrame> = emu.boot_frames(ms(0));
    assert_eq!(ids(&boot), vec![0x702, 0x703]);
    emu.on_plant_state(ms(0), &state(x0, 0.0, phi0, 0.0));
    let out = emu.control(ms(0), &frame(0x000, &[0x01, 0x00]));
    assert!(out.is_empty());
    emu
}

fn ids(frames: &[TestFrame]) -> Vec<u16> {
    frames
        .iter()
        .map(|f| frame_cob_id(f).unwrap().raw())
        .collect()
}

/// Send a SYNC at `t`; return (cart i32, pendulum u32) from the two TPDOs.
fn sync(emu: &mut Emulator, t: Duration) -> (i32, u32) {
    let frames = emu.control(t, &frame(0x080, &[]));
    assert_eq!(ids(&frames), vec![0x182, 0x183], "TPDOs on SYNC");
    let word = |f: &TestFrame| <[u8; 4]>::try_from(f.data()).unwrap();
    (
        i32::from_le_bytes(word(&frames[0])),
        u32::from_le_bytes(word(&frames[1])),
    )
}

fn sdo(emu: &mut Emulator, t: Duration, node: u8, request: [u8; 8]) -> [u8; 8] {
    let frames = emu.control(t, &frame(0x600 + u16::from(node), &request));
    assert_eq!(ids(&frames), vec![0x580 + u16::from(node)]);
    frames[0].data().try_into().unwrap()
}

fn download(index: u16, sub: u8, data: &[u8]) -> [u8; 8] {
    let n = 4 - data.len() as u8;
    let mut req = [
        0x23 | (n << 2),
        index as u8,
        (index >> 8) as u8,
        sub,
        0,
        0,
        0,
        0,
    ];
    req[4..4 + data.len()].copy_from_slice(data);
    req
}

fn upload(index: u16, sub: u8) -> [u8; 8] {
    [0x40, index as u8, (index >> 8) as u8, sub, 0, 0, 0, 0]
}

fn abort_code(response: [u8; 8]) -> u32 {
    assert_eq!(response[0], 0x80, "not an abort: {response:x?}");
    u32::from_le_bytes([response[4], response[5], response[6], response[7]])
}

fn upload_u32(response: [u8; 8]) -> u32 {
    assert_eq!(
        response[0] & 0xE3,
        0x43,
        "not an expedited upload: {response:x?}"
    );
    u32::from_le_bytes([response[4], response[5], response[6], response[7]])
}

const COUNT_RAD: f64 = TAU / 4096.0;

#[test]
fn quantisation_relative_to_power_on() {
    let setup = Setup::from_config(&Config::default()).unwrap();
    let mut emu = operational(&setup, 0.2, 0.0);
    // Power-on position reads 0.
    assert_eq!(sync(&mut emu, ms(10)), (0, 0));
    // +0.1234567 m from power-on = 12345.67 counts of 10 µm → 12345.
    emu.on_plant_state(ms(15), &state(0.323_456_7, 0.0, 6.5 * COUNT_RAD, 0.0));
    assert_eq!(sync(&mut emu, ms(20)), (12_345, 6));
    // Below the origin floor goes down. The default range is the full 32 bits, so the
    // rotary UNSIGNED32 value is the two's complement of the signed count.
    emu.on_plant_state(ms(25), &state(0.2 - 0.5e-6, 0.0, -0.5 * COUNT_RAD, 0.0));
    assert_eq!(sync(&mut emu, ms(30)), (-1, u32::MAX));
    emu.on_plant_state(ms(35), &state(0.1, 0.0, -PI, 0.0));
    assert_eq!(sync(&mut emu, ms(40)), (-10_000, (-2048i32) as u32));
    emu.on_plant_state(ms(45), &state(0.2, 0.0, TAU + 3.5 * COUNT_RAD, 0.0));
    assert_eq!(sync(&mut emu, ms(50)).1, 4096 + 3);
}

#[test]
fn a_reversed_mounting_in_the_truth_flips_the_counts_sent() {
    let moves = [
        (0.2, 0.0),
        (0.223_45, 6.5 * COUNT_RAD),
        (0.1, -PI / 2.0),
        (0.2 + 10e-6, COUNT_RAD),
    ];
    let counts = |edit: fn(&mut Config)| -> Vec<(i32, i32)> {
        let mut emu = operational(&setup_with(edit), 0.2, 0.0);
        let mut out = Vec::new();
        for (k, (x, phi)) in moves.iter().enumerate() {
            let t = 10 * k as u64;
            emu.on_plant_state(ms(t + 5), &state(*x, 0.0, *phi, 0.0));
            let (cart, pendulum) = sync(&mut emu, ms(t + 10));
            out.push((cart, pendulum as i32));
        }
        out
    };
    let upright = counts(|_| {});
    assert_eq!(
        upright,
        vec![(0, 0), (2_345, 6), (-10_000, -1024), (1, 1)],
        "the model's directions"
    );
    // On exact grid lines the floor is symmetric, so a reversed mounting negates the count.
    let cart_reversed = counts(|c| c.truth.cart_encoder_direction = -1);
    assert_eq!(
        cart_reversed,
        vec![(0, 0), (-2_345, 6), (10_000, -1024), (-1, 1)]
    );
    let pendulum_reversed = counts(|c| c.truth.pendulum_encoder_direction = -1);
    assert_eq!(
        pendulum_reversed,
        vec![(0, 0), (2_345, -7), (-10_000, 1024), (1, -1)]
    );
}

#[test]
fn rotary_wrap_around_at_the_total_measuring_range() {
    let setup = Setup::from_config(&Config::default()).unwrap();
    let mut emu = operational(&setup, 0.0, 0.0);
    // Not writable while operational.
    let abort = sdo(
        &mut emu,
        ms(1),
        3,
        download(0x6002, 0, &4096u32.to_le_bytes()),
    );
    assert_eq!(abort_code(abort), 0x0800_0022);
    emu.control(ms(2), &frame(0x000, &[0x80, 0x03]));
    let ack = sdo(
        &mut emu,
        ms(3),
        3,
        download(0x6002, 0, &4096u32.to_le_bytes()),
    );
    assert_eq!(ack[0], 0x60);
    assert_eq!(upload_u32(sdo(&mut emu, ms(3), 3, upload(0x6002, 0))), 4096);
    // The linear encoder has no measuring range to set.
    let abort = sdo(
        &mut emu,
        ms(3),
        2,
        download(0x6002, 0, &4096u32.to_le_bytes()),
    );
    assert_eq!(abort_code(abort), 0x0601_0002);
    emu.control(ms(4), &frame(0x000, &[0x01, 0x03]));
    let mut at = |phi: f64, t: u64| {
        emu.on_plant_state(ms(t - 1), &state(0.0, 0.0, phi, 0.0));
        sync(&mut emu, ms(t)).1
    };
    assert_eq!(at(0.5 * COUNT_RAD, 10), 0);
    assert_eq!(at(-0.5 * COUNT_RAD, 20), 4095);
    assert_eq!(at(PI, 30), 2048);
    assert_eq!(at(-PI, 40), 2048);
    assert_eq!(at(TAU + 3.5 * COUNT_RAD, 50), 3);
    assert_eq!(at(-2.0 * TAU - 1.5 * COUNT_RAD, 60), 4094);
    // A preset outside the range is refused, inside it is taken.
    emu.control(ms(61), &frame(0x000, &[0x80, 0x03]));
    let abort = sdo(
        &mut emu,
        ms(62),
        3,
        download(0x6003, 0, &4096u32.to_le_bytes()),
    );
    assert_eq!(abort_code(abort), 0x0609_0030);
    let ack = sdo(
        &mut emu,
        ms(62),
        3,
        download(0x6003, 0, &4000u32.to_le_bytes()),
    );
    assert_eq!(ack[0], 0x60);
    emu.control(ms(63), &frame(0x000, &[0x01, 0x03]));
    emu.on_plant_state(
        ms(69),
        &state(
            0.0,
            0.0,
            -2.0 * TAU - 1.5 * COUNT_RAD + 100.0 * COUNT_RAD,
            0.0,
        ),
    );
    assert_eq!(sync(&mut emu, ms(70)).1, 4);
}

#[test]
fn extrapolated_to_the_sync_receive_time_minus_latency() {
    let setup = Setup::from_config(&Config::default()).unwrap();
    let mut emu = operational(&setup, 0.0, 0.0);
    // 1 m/s received at 100 ms; SYNC 5 ms later: 5 mm = 500 counts.
    // 20000 counts/s on the pendulum: 100 counts.
    emu.on_plant_state(ms(100), &state(0.0, 1.0, 0.0, 20_000.0 * COUNT_RAD));
    assert_eq!(sync(&mut emu, ms(105)), (500, 100));
    let late = setup_with(|c| c.encoders.sample_latency_us = 1000);
    let mut emu = operational(&late, 0.0, 0.0);
    emu.on_plant_state(ms(100), &state(0.0, 1.0, 0.0, 0.0));
    assert_eq!(sync(&mut emu, ms(105)).0, 400);
    // Sampled before the state arrived: extrapolated backwards.
    emu.on_plant_state(ms(200), &state(0.1, 1.0, 0.0, 0.0));
    assert_eq!(sync(&mut emu, us(200_500)).0, 9_950);
    // A stalled plant link is held, not run away with.
    assert_eq!(sync(&mut emu, ms(10_000)).0, 10_000 + 5_000);
}

#[test]
fn preset_sets_the_position_value() {
    let setup = Setup::from_config(&Config::default()).unwrap();
    // Powered on hanging down: reads 0 there.
    let mut emu = operational(&setup, 0.0, PI);
    assert_eq!(sync(&mut emu, ms(10)), (0, 0));
    // The controller presets the hanging position to half a turn, the cart to -500.
    let ack = sdo(
        &mut emu,
        ms(11),
        3,
        download(0x6003, 0, &2048u32.to_le_bytes()),
    );
    assert_eq!(ack[0], 0x60);
    let ack = sdo(
        &mut emu,
        ms(11),
        2,
        download(0x6003, 0, &(-500i32).to_le_bytes()),
    );
    assert_eq!(ack[0], 0x60);
    assert_eq!(sync(&mut emu, ms(20)), (-500, 2048));
    // Upright is now 0.
    emu.on_plant_state(ms(25), &state(0.001, 0.0, 0.0, 0.0));
    assert_eq!(sync(&mut emu, ms(30)), (-400, 0));
    // 0x6004 read over SDO is the present position.
    emu.on_plant_state(ms(40), &state(0.002, 0.0, 0.0, 0.0));
    let value = upload_u32(sdo(&mut emu, ms(41), 2, upload(0x6004, 0)));
    assert_eq!(value as i32, -300);
}

#[test]
fn direction_reversal() {
    let setup = Setup::from_config(&Config::default()).unwrap();
    let mut emu = operational(&setup, 0.0, 0.0);
    assert_eq!(
        sdo(&mut emu, ms(1), 2, download(0x6000, 0, &[0x01, 0x00]))[0],
        0x60
    );
    emu.on_plant_state(ms(5), &state(0.001, 0.0, 0.0, 0.0));
    assert_eq!(sync(&mut emu, ms(10)).0, -100);
}

#[test]
fn sdo_objects_and_aborts() {
    let setup = Setup::from_config(&Config::default()).unwrap();
    let mut emu = operational(&setup, 0.0, 0.0);
    let t = ms(1);
    assert_eq!(
        upload_u32(sdo(&mut emu, t, 2, upload(0x1000, 0))),
        0x0006_0196
    );
    assert_eq!(
        upload_u32(sdo(&mut emu, t, 3, upload(0x1000, 0))),
        0x0004_0196
    );
    assert_eq!(upload_u32(sdo(&mut emu, t, 3, upload(0x6001, 0))), 4096);
    assert_eq!(upload_u32(sdo(&mut emu, t, 3, upload(0x6002, 0))), 0);
    assert_eq!(upload_u32(sdo(&mut emu, t, 2, upload(0x6001, 0))), 10_000);
    assert_eq!(
        upload_u32(sdo(&mut emu, t, 2, upload(0x1A00, 1))),
        0x6004_0020
    );
    assert_eq!(
        upload_u32(sdo(&mut emu, t, 2, upload(0x1800, 1))),
        0x4000_0182
    );
    assert_eq!(upload_u32(sdo(&mut emu, t, 3, upload(0x1018, 4))), 3);
    let r = sdo(&mut emu, t, 2, upload(0x1017, 0));
    assert_eq!(&r[..6], &[0x4B, 0x17, 0x10, 0x00, 100, 0]);
    for (node, request, code) in [
        (2, upload(0x6010, 0), 0x0602_0000),
        (2, upload(0x6004, 1), 0x0609_0011),
        (2, download(0x6004, 0, &[1, 0, 0, 0]), 0x0601_0002),
        (3, download(0x6001, 0, &[1, 0, 0, 0]), 0x0601_0002),
        (2, download(0x6200, 0, &[1, 0, 0, 0]), 0x0607_0010),
        (2, download(0x6003, 0, &[1, 0]), 0x0607_0010),
        (2, download(0x6000, 0, &[0x04, 0x00]), 0x0609_0030),
        (2, download(0x1A00, 0, &[0]), 0x0800_0022),
        // The device name is a constant: a segmented download is refused at the initiate.
        (3, [0x21, 0x08, 0x10, 0x00, 10, 0, 0, 0], 0x0601_0002),
        // A block download is not implemented.
        (3, [0xC6, 0x08, 0x10, 0x00, 10, 0, 0, 0], 0x0504_0001),
    ] {
        assert_eq!(
            abort_code(sdo(&mut emu, t, node, request)),
            code,
            "{request:x?}"
        );
    }
}

#[test]
fn no_tpdo_before_operational() {
    let setup = Setup::from_config(&Config::default()).unwrap();
    let mut emu = Emulator::new(&setup);
    let _: Vec<TestFrame> = emu.boot_frames(ms(0));
    assert!(emu.control(ms(10), &frame(0x080, &[])).is_empty());
    emu.control(ms(11), &frame(0x000, &[0x01, 0x02]));
    // Only the cart encoder was started.
    let frames = emu.control(ms(20), &frame(0x080, &[]));
    assert_eq!(ids(&frames), vec![0x182]);
    emu.control(ms(21), &frame(0x000, &[0x02, 0x00]));
    assert!(emu.control(ms(30), &frame(0x080, &[])).is_empty());
}

#[test]
fn heartbeats_of_both_nodes() {
    let setup = Setup::from_config(&Config::default()).unwrap();
    let mut emu = operational(&setup, 0.0, 0.0);
    assert_eq!(emu.next_deadline(), Some(ms(100)));
    let frames: Vec<TestFrame> = emu.poll_frames(ms(100));
    assert_eq!(ids(&frames), vec![0x702, 0x703]);
    assert!(frames.iter().all(|f| f.data() == [0x05]));
}

#[test]
fn noise_statistics_and_seeding() {
    let run = |seed: u64| {
        let setup = setup_with(|c| {
            c.encoders.cart_noise_counts = 2.0;
            c.encoders.seed = seed;
        });
        let mut emu = operational(&setup, 0.0, 0.0);
        // 100.5 counts: floor(100.5 + n) has mean 100 and variance σ² + 1/12.
        emu.on_plant_state(ms(1), &state(100.5 * 10e-6, 0.0, 0.0, 0.0));
        (0..20_000u64)
            .map(|k| f64::from(sync(&mut emu, ms(1) + us(k)).0))
            .collect::<Vec<_>>()
    };
    let samples = run(7);
    let n = samples.len() as f64;
    let mean = samples.iter().sum::<f64>() / n;
    let var = samples.iter().map(|s| (s - mean).powi(2)).sum::<f64>() / (n - 1.0);
    let expected_var = 4.0 + 1.0 / 12.0;
    eprintln!("noise: mean {mean:.4} counts, variance {var:.4} (expected 100, {expected_var:.4})");
    assert!((mean - 100.0).abs() < 0.05, "mean {mean}");
    assert!((var - expected_var).abs() < 0.15, "variance {var}");
    // Quantised: every sample is a whole count.
    assert!(samples.iter().all(|s| s.fract() == 0.0));
    assert_eq!(run(7)[..100], samples[..100], "same seed, same noise");
    assert_ne!(run(8)[..100], samples[..100], "another seed, other noise");
}

#[test]
fn pendulum_noise_leaves_the_cart_clean() {
    let setup = setup_with(|c| c.encoders.pendulum_noise_counts = 3.0);
    let mut emu = operational(&setup, 0.0, 0.0);
    emu.on_plant_state(ms(1), &state(0.0, 0.0, 0.5 * COUNT_RAD, 0.0));
    let readings: Vec<(i32, u32)> = (0..200).map(|k| sync(&mut emu, ms(2 + k))).collect();
    assert!(readings.iter().all(|r| r.0 == 0));
    assert!(readings.iter().any(|r| r.1 != 0));
}

fn faulty(faults: Vec<SensorFault>) -> Emulator {
    let setup = setup_with(|c| c.encoders.faults = faults);
    operational(&setup, 0.0, 0.0)
}

#[test]
fn stuck_fault_freezes_the_value() {
    let mut emu = faulty(vec![SensorFault::Stuck {
        encoder: EncoderRole::Cart,
        at_s: 0.05,
        duration_s: 0.03,
    }]);
    let mut readings = Vec::new();
    for k in 1..=10u64 {
        // The cart moves 1 mm per 10 ms.
        emu.on_plant_state(ms(10 * k - 1), &state(k as f64 * 1e-3, 0.0, 0.0, 0.0));
        readings.push(sync(&mut emu, ms(10 * k)).0);
    }
    assert_eq!(
        readings,
        vec![100, 200, 300, 400, 400, 400, 400, 800, 900, 1000]
    );
}

#[test]
fn silent_fault_drops_the_tpdo() {
    let mut emu = faulty(vec![SensorFault::Silent {
        encoder: EncoderRole::Pendulum,
        at_s: 0.02,
        duration_s: 0.02,
    }]);
    let mut seen = Vec::new();
    for k in 1..=5u64 {
        let frames = emu.control(ms(10 * k), &frame(0x080, &[]));
        seen.push(ids(&frames));
    }
    assert_eq!(
        seen,
        vec![
            vec![0x182, 0x183],
            vec![0x182],
            vec![0x182],
            vec![0x182, 0x183],
            vec![0x182, 0x183]
        ]
    );
    assert_eq!(emu.pendulum().stats().tpdos_suppressed, 2);
    // The heartbeat goes on.
    let hb: Vec<TestFrame> = emu.poll_frames(ms(100));
    assert_eq!(ids(&hb), vec![0x702, 0x703]);
}

#[test]
fn jump_fault_offsets_for_good() {
    let mut emu = faulty(vec![SensorFault::Jump {
        encoder: EncoderRole::Pendulum,
        at_s: 0.025,
        counts: 40,
    }]);
    let readings: Vec<u32> = (1..=5u64).map(|k| sync(&mut emu, ms(10 * k)).1).collect();
    assert_eq!(readings, vec![0, 0, 40, 40, 40]);
}

#[test]
fn cyclic_timer_replaces_sync() {
    let setup = Setup::from_config(&Config::default()).unwrap();
    let mut emu = operational(&setup, 0.0, 0.0);
    // 0x6200 = 20 ms on the pendulum encoder.
    let ack = sdo(&mut emu, ms(1), 3, download(0x6200, 0, &[20, 0]));
    assert_eq!(ack[0], 0x60);
    assert_eq!(
        upload_u32(sdo(&mut emu, ms(1), 3, upload(0x1800, 5))) & 0xFFFF,
        20
    );
    let frames = emu.control(ms(10), &frame(0x080, &[]));
    assert_eq!(
        ids(&frames),
        vec![0x182],
        "the pendulum no longer answers SYNC"
    );
    let mut times = Vec::new();
    for t in 2..=70u64 {
        let frames: Vec<TestFrame> = emu.poll_frames(ms(t));
        if ids(&frames).contains(&0x183) {
            times.push(t);
        }
    }
    assert_eq!(times, vec![21, 41, 61]);
    // Back to SYNC.
    sdo(&mut emu, ms(71), 3, download(0x6200, 0, &[0, 0]));
    let frames = emu.control(ms(80), &frame(0x080, &[]));
    assert_eq!(ids(&frames), vec![0x182, 0x183]);
}

#[test]
fn reset_node_counts_from_zero_again() {
    let setup = Setup::from_config(&Config::default()).unwrap();
    let mut emu = operational(&setup, 0.0, 0.0);
    emu.on_plant_state(ms(5), &state(0.01, 0.0, 0.0, 0.0));
    assert_eq!(sync(&mut emu, ms(10)).0, 1_000);
    let boot = emu.control(ms(11), &frame(0x000, &[0x81, 0x02]));
    assert_eq!(ids(&boot), vec![0x702]);
    emu.control(ms(12), &frame(0x000, &[0x01, 0x00]));
    assert_eq!(sync(&mut emu, ms(20)).0, 0);
}

#[test]
fn malformed_and_unexpected_frames_are_counted() {
    let setup = Setup::from_config(&Config::default()).unwrap();
    let mut emu = operational(&setup, 0.0, 0.0);
    emu.handle_plant_link(ms(1), &frame(0x010, &[1, 2, 3]));
    emu.handle_plant_link(ms(1), &frame(0x011, &[0; 8]));
    let mut bad = state(0.0, 0.0, 0.0, 0.0).to_bytes();
    bad[45] = 9;
    let fd: TestFrame = protocol::frame::fd(CobId::new(0x010).unwrap(), &bad).unwrap();
    emu.handle_plant_link(ms(1), &fd);
    let good: TestFrame = state(0.001, 0.0, 0.0, 0.0).to_frame().unwrap();
    emu.handle_plant_link(ms(2), &good);
    assert!(emu.control(ms(3), &frame(0x602, &[0x40])).is_empty());
    assert!(emu.control(ms(3), &frame(0x000, &[0x01])).is_empty());
    assert!(emu.control(ms(3), &frame(0x181, &[0; 6])).is_empty());
    // Normal traffic of other nodes is not unexpected.
    assert!(emu.control(ms(3), &frame(0x701, &[0x05])).is_empty());
    assert!(emu.control(ms(3), &frame(0x000, &[0x01, 0x01])).is_empty());
    let c = emu.counters();
    assert_eq!(c.plant_link_malformed, 3);
    assert_eq!(c.plant_states, 2);
    assert_eq!(c.malformed, 2);
    assert_eq!(c.unexpected, 1);
    assert_eq!(sync(&mut emu, ms(10)).0, 100);
}

#[test]
fn rotary_plant_arm_encoder() {
    let setup = setup_with(|c| {
        c.plant.kind = rig::PlantKind::Rotary;
        c.apply_plant_defaults();
    });
    let mut emu = operational(&setup, 0.0, 0.0);
    emu.on_plant_state(ms(5), &state(-2.5 * COUNT_RAD, 0.0, 0.0, 0.0));
    assert_eq!(sync(&mut emu, ms(10)).0, -3);
    let r = sdo(&mut emu, ms(11), 2, upload(0x1000, 0));
    assert_eq!(upload_u32(r), 0x0004_0196);
}

#[test]
fn dictionaries_match_the_device_descriptions() {
    use protocol::devices::{LINEAR_ENCODER, ObjectDescription, ROTARY_ENCODER};
    use slave::ObjectDictionary;

    let setup = Setup::from_config(&Config::default()).unwrap();
    for (encoder, table) in [
        (&setup.cart, LINEAR_ENCODER),
        (&setup.pendulum, ROTARY_ENCODER),
    ] {
        let od = encoder_emulator::node::dictionary(encoder, setup.heartbeat_period_ms);
        let ours: Vec<_> = od.entries().map(|(addr, _)| addr).collect();
        let theirs: Vec<_> = table.iter().map(|d: &ObjectDescription| d.addr).collect();
        for addr in &theirs {
            assert!(ours.contains(addr), "{addr} described but missing");
        }
        for addr in &ours {
            assert!(theirs.contains(addr), "{addr} present but not described");
        }
        for d in table {
            let info = od.info(d.addr).unwrap();
            assert_eq!(info.data_type, d.data_type, "{} type", d.addr);
            assert_eq!(info.pdo_mappable, d.pdo_mappable, "{} mappable", d.addr);
            // Addition over the description: a rotary encoder's measuring range is writable
            // (in pre-operational), so a master can ask for a single-turn reading.
            let access = if encoder.scale.is_rotary() && d.addr == ObjectAddr::new(0x6002, 0) {
                slave::Access::ReadWrite
            } else {
                d.access
            };
            assert_eq!(info.access, access, "{} access", d.addr);
        }
    }
}

proptest::proptest! {
    #[test]
    fn arbitrary_frames_never_panic(
        steps in proptest::collection::vec(
            (0u16..=0x7FF, proptest::collection::vec(proptest::prelude::any::<u8>(), 0..=8), proptest::prelude::any::<bool>()),
            0..40,
        ),
        x in -1e3f64..1e3,
        v in -1e3f64..1e3,
    ) {
        let setup = setup_with(|c| {
            c.encoders.cart_noise_counts = 1.0;
            c.encoders.faults = vec![SensorFault::Jump { encoder: EncoderRole::Cart, at_s: 0.01, counts: i64::MAX }];
        });
        let mut emu = operational(&setup, 0.0, 0.0);
        let mut t = ms(1);
        for (id, data, plant) in steps {
            t += us(700);
            if plant {
                emu.handle_plant_link(t, &frame(id, &data));
                emu.on_plant_state(t, &state(x, v, x, v));
            } else {
                for f in emu.control(t, &frame(id, &data)) {
                    proptest::prop_assert!(f.data().len() <= 8);
                }
            }
            let _: Vec<TestFrame> = emu.poll_frames(t);
        }
    }
}

/// A drive publishing every 10 ms, 2.5 ms before each SYNC (as the drive emulator does with
/// `drive.plant_state_every = 10`), while a stiff loop reverses the servo command at every
/// SYNC (the oscillation at half the sample rate it must not feed): each state is
/// extrapolated over 2.5 ms of a servo still following its last command. Read to first order
/// the cart is off by several counts with the sign of the last reversal; with the
/// acceleration the drive publishes, by less than a count.
#[test]
fn a_state_published_before_the_sync_is_read_at_the_sync_to_second_order() {
    let config = Config::default();
    let setup = Setup::from_config(&config).unwrap();
    let worst_error_counts = |with_acceleration: bool| -> i32 {
        let mut sim = config.simulator();
        sim.release();
        let origin = sim.plant().position();
        let mut emu = operational(&setup, origin, 0.0);
        let mut worst = 0;
        let mut u = 0.1;
        for k in 1..=60u32 {
            let sync_s = f64::from(k) * 10e-3;
            sim.advance_to(sync_s - 2.5e-3, u);
            let s = sim.plant().state();
            let d = sim.derivative(u);
            let published = PlantState {
                acceleration: if with_acceleration {
                    [d[1] as f32, d[3] as f32]
                } else {
                    [0.0; 2]
                },
                ..state(s[0], s[1], s[2], s[3])
            };
            emu.on_plant_state(Duration::from_secs_f64(sim.time_s()), &published);
            sim.advance_to(sync_s, u);
            let (counts, _) = sync(&mut emu, Duration::from_secs_f64(sim.time_s()));
            let true_counts = ((sim.plant().position() - origin) / 10e-6).floor() as i32;
            if k > 10 {
                worst = worst.max((counts - true_counts).abs());
            }
            u = -u;
        }
        worst
    };
    let first_order = worst_error_counts(false);
    let second_order = worst_error_counts(true);
    assert!(
        first_order >= 3,
        "first order: off by {first_order} counts (the case this guards against)"
    );
    assert!(
        second_order <= 1,
        "second order: off by {second_order} counts, against {first_order} at first order"
    );
}
