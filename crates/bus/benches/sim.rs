//! Frames per second through the simulated bus under tokio's paused clock.
//!
//! Three ports — a controller, a drive and an encoder — run a SYNC cycle every 10 ms of virtual
//! time: SYNC, 8 answers from the drive, 7 from the encoder, one command from the controller
//! (17 frames per cycle, the order of what `controller sim` moves per cycle). One iteration is
//! 100 cycles, one simulated second; criterion's throughput is frames per wall-clock second, and
//! 1 s divided by the time per iteration is the real-time factor.

use std::time::Duration;

use bus::sim::{SimBus, SimConfig};
use bus::{Bus, Filter, Frame};
use criterion::{Criterion, Throughput, criterion_group, criterion_main};
use embedded_can::{Frame as _, StandardId};

const CYCLES: u32 = 100;
const FRAMES_PER_CYCLE: u64 = 17;

fn frame(id: u16, data: &[u8]) -> Frame {
    Frame::new(StandardId::new(id).unwrap(), data).unwrap()
}

/// Runs `CYCLES` control cycles; returns the frames the controller received.
async fn cycles(config: SimConfig) -> u64 {
    let sim = SimBus::new(config);
    let mut controller = sim.port("controller");
    let mut nodes = Vec::new();
    for (name, base, answers) in [("drive", 0x181u16, 8u16), ("encoder", 0x191, 7)] {
        let mut port = sim.port(name);
        port.set_filters(&[Filter::standard(0x080), Filter::standard(0x201)])
            .unwrap();
        nodes.push(tokio::spawn(async move {
            loop {
                match port.recv().await {
                    Ok(rx) if rx.frame.raw_id() == 0x080 => {
                        for offset in 0..answers {
                            let _ = port
                                .send(&frame(base + offset, &[0x11, 0x22, 0x33, 0x44]))
                                .await;
                        }
                    }
                    Ok(_) => {}
                    Err(error) if error.is_fatal() => return,
                    Err(_) => {}
                }
            }
        }));
    }
    let start = tokio::time::Instant::now();
    let mut received = 0;
    for cycle in 0..CYCLES {
        tokio::time::sleep_until(start + Duration::from_millis(10) * cycle).await;
        controller
            .send(&frame(0x080, &[cycle as u8]))
            .await
            .unwrap();
        // Collect the answers until a deadline, as a control loop does.
        let deadline = tokio::time::sleep(Duration::from_millis(5));
        tokio::pin!(deadline);
        let mut this_cycle = 0;
        while this_cycle < 15 {
            tokio::select! {
                rx = controller.recv() => {
                    if rx.is_ok() {
                        this_cycle += 1;
                    }
                }
                () = &mut deadline => break,
            }
        }
        received += this_cycle;
        controller
            .send(&frame(0x201, &[0x0F, 0, 0, 0, 0, 0]))
            .await
            .unwrap();
    }
    sim.shutdown();
    for node in nodes {
        node.await.unwrap();
    }
    received
}

fn run(config: &SimConfig) -> u64 {
    tokio::runtime::Builder::new_current_thread()
        .enable_time()
        .start_paused(true)
        .build()
        .unwrap()
        .block_on(cycles(config.clone()))
}

fn bench(c: &mut Criterion) {
    let mut group = c.benchmark_group("sim_bus_3_ports");
    group.throughput(Throughput::Elements(u64::from(CYCLES) * FRAMES_PER_CYCLE));
    group.sample_size(20);
    let timed = SimConfig::classic("vcan0", 1_000_000);
    assert_eq!(run(&timed), u64::from(CYCLES) * 15);
    group.bench_function("1Mbit_17_frames_per_10ms", |b| b.iter(|| run(&timed)));
    let ideal = SimConfig {
        ideal: true,
        ..SimConfig::default()
    };
    assert_eq!(run(&ideal), u64::from(CYCLES) * 15);
    group.bench_function("ideal_17_frames_per_10ms", |b| b.iter(|| run(&ideal)));
    group.finish();
}

criterion_group!(benches, bench);
criterion_main!(benches);
