//! The simulated bus under tokio's paused clock.

use std::time::Duration;

use bus::sim::{SimBus, SimConfig, SimFaults, SimPort};
use bus::{Bus, Error, Filter, Frame, Received, Stuffing, Timestamp};
use embedded_can::{Frame as _, StandardId};
use tokio::time::{Instant, sleep, timeout};

const EPOCH: Duration = Duration::from_secs(1_700_000_000);

fn frame(id: u16, data: &[u8]) -> Frame {
    Frame::new(StandardId::new(id).unwrap(), data).unwrap()
}

fn at(micros: u64) -> Timestamp {
    Timestamp::new(EPOCH + Duration::from_micros(micros))
}

fn micros_since_epoch(ts: Timestamp) -> u64 {
    (ts.since_epoch() - EPOCH).as_micros() as u64
}

fn exact_bits(frame: &Frame) -> u64 {
    u64::from(frame.bits(Stuffing::Exact).total())
}

/// Receives within `limit` of virtual time, or `None`.
async fn recv_within(port: &mut SimPort, limit: Duration) -> Option<Result<Received, Error>> {
    timeout(limit, port.recv()).await.ok()
}

async fn recv_frame(port: &mut SimPort) -> Received {
    recv_within(port, Duration::from_secs(1))
        .await
        .expect("a frame within 1 s")
        .expect("a frame, not an error")
}

#[tokio::test(start_paused = true)]
async fn transmission_time_at_one_megabit_matches_bit_count() {
    let sim = SimBus::new(SimConfig::classic("vcan0", 1_000_000));
    let mut sender = sim.port("sender");
    let mut receiver = sim.port("receiver");
    let first = frame(0x123, &[0xDE, 0xAD, 0xBE, 0xEF]);
    let second = frame(0x080, &[0x01]);
    // protocol::bits: 81 and 59 bits with exact stuffing, intermission included.
    assert_eq!(exact_bits(&first), 81);
    assert_eq!(exact_bits(&second), 59);
    sender.send(&first).await.unwrap();
    sender.send(&second).await.unwrap();

    let rx1 = recv_frame(&mut receiver).await;
    let rx2 = recv_frame(&mut receiver).await;
    assert_eq!(rx1.frame, first);
    assert_eq!(rx2.frame, second);
    // Received at end of frame: 81 − 3 intermission bits after the start at t = 0. The second
    // frame starts when the bus is free (81 µs) and ends 59 − 3 µs later.
    assert_eq!(rx1.timestamp, at(78));
    assert_eq!(rx2.timestamp, at(81 + 56));
    let stats = sim.stats();
    assert_eq!(stats.busy, Duration::from_micros(81 + 59));
    assert_eq!(stats.frames, 2);
}

#[tokio::test(start_paused = true)]
async fn lower_identifier_wins_arbitration_and_queues_are_fifo() {
    let sim = SimBus::new(SimConfig::default());
    let mut a = sim.port("a");
    let mut b = sim.port("b");
    let mut c = sim.port("c");
    let mut monitor = sim.port("monitor");
    // All queued at the same instant on an idle bus. Port a has 0x050 stuck behind its 0x300.
    a.send(&frame(0x300, &[3])).await.unwrap();
    a.send(&frame(0x050, &[5])).await.unwrap();
    b.send(&frame(0x100, &[1])).await.unwrap();
    c.send(&frame(0x200, &[2])).await.unwrap();

    let mut order = Vec::new();
    let mut end = 0;
    let mut start = 0;
    for _ in 0..4 {
        let rx = recv_frame(&mut monitor).await;
        let eof = micros_since_epoch(rx.timestamp);
        // Back to back: each frame starts when the previous one's intermission ends.
        assert_eq!(eof, start + exact_bits(&rx.frame) - 3);
        start = eof + 3;
        end = eof;
        order.push(rx.frame.raw_id());
    }
    assert_eq!(order, [0x100, 0x200, 0x300, 0x050]);
    assert!(end > 0);
}

/// Nodes that answer a frame at once, one straight away and one after asking another task
/// (away from its port meanwhile): both answers arbitrate against the frame queued before them.
#[tokio::test(start_paused = true)]
async fn answers_arbitrate_with_frames_queued_before_them() {
    let sim = SimBus::new(SimConfig::default());
    let mut master = sim.port("master");
    let mut quick = sim.port("quick");
    let mut busy = sim.port("busy");
    let mut tap = sim.tap();
    let quick = tokio::spawn(async move {
        recv_frame(&mut quick).await;
        quick.send(&frame(0x181, &[1])).await.unwrap();
        // Waits in `recv` again, as a node does.
        recv_within(&mut quick, Duration::from_millis(5)).await;
    });
    let (ask, mut asked) = tokio::sync::mpsc::channel::<tokio::sync::oneshot::Sender<u8>>(1);
    let helper = tokio::spawn(async move {
        while let Some(reply) = asked.recv().await {
            let _ = reply.send(2);
        }
    });
    let busy = tokio::spawn(async move {
        recv_frame(&mut busy).await;
        let (reply, answer) = tokio::sync::oneshot::channel();
        ask.send(reply).await.unwrap();
        let byte = answer.await.unwrap();
        busy.send(&frame(0x182, &[byte])).await.unwrap();
        recv_within(&mut busy, Duration::from_millis(5)).await;
    });
    tokio::task::yield_now().await;
    // The SYNC, and behind it in the same queue a frame that contends with the answers.
    master.send(&frame(0x080, &[1])).await.unwrap();
    master.send(&frame(0x300, &[3])).await.unwrap();
    quick.await.unwrap();
    busy.await.unwrap();
    helper.await.unwrap();
    let mut order = Vec::new();
    for _ in 0..4 {
        let record = timeout(Duration::from_secs(1), tap.recv()).await;
        order.push(record.unwrap().unwrap().frame.raw_id());
    }
    assert_eq!(order, [0x080, 0x181, 0x182, 0x300]);
}

#[tokio::test(start_paused = true)]
async fn later_frames_wait_for_the_bus_and_then_arbitrate() {
    let sim = SimBus::new(SimConfig::classic("vcan0", 50_000));
    let mut long = sim.port("long");
    let mut late = sim.port("late");
    let mut monitor = sim.port("monitor");
    // 8 bytes at 50 kbit/s: over 2 ms on the wire.
    let first = frame(0x700, &[0x55; 8]);
    long.send(&first).await.unwrap();
    long.send(&frame(0x600, &[])).await.unwrap();
    // One clock tick later, while `first` is still on the wire, a higher-priority frame arrives.
    sleep(Duration::from_millis(1)).await;
    late.send(&frame(0x010, &[])).await.unwrap();
    let ids: Vec<u32> = [
        recv_frame(&mut monitor).await,
        recv_frame(&mut monitor).await,
        recv_frame(&mut monitor).await,
    ]
    .iter()
    .map(|rx| rx.frame.raw_id())
    .collect();
    assert_eq!(ids, [0x700, 0x010, 0x600]);
}

#[tokio::test(start_paused = true)]
async fn an_answer_is_timed_from_the_frame_it_answers() {
    let sim = SimBus::new(SimConfig::default());
    let mut controller = sim.port("controller");
    let mut drive = sim.port("drive");
    let sync = frame(0x080, &[0x01]);
    let answer = frame(0x181, &[0x37, 0x06, 0x10, 0x27, 0x00, 0x00]);
    let drive_task = tokio::spawn(async move {
        let rx = recv_frame(&mut drive).await;
        assert_eq!(rx.frame.raw_id(), 0x080);
        drive.send(&answer).await.unwrap();
        rx.timestamp
    });
    controller.send(&sync).await.unwrap();
    let reply = recv_frame(&mut controller).await;
    let sync_eof = drive_task.await.unwrap();
    assert_eq!(sync_eof, at(exact_bits(&sync) - 3));
    // The answer is queued at the SYNC's end of frame, starts when the bus is free three bit
    // times later, and is received at its own end of frame — microseconds, not a clock tick.
    assert_eq!(
        reply.timestamp,
        at(exact_bits(&sync) + exact_bits(&reply.frame) - 3)
    );
    assert!(micros_since_epoch(reply.timestamp) < 1000);
    // The controller's reaction time to the answer, on the bus clock: zero, not a clock tick.
    assert_eq!(controller.now(), reply.timestamp);
}

#[tokio::test(start_paused = true)]
async fn a_sender_does_not_receive_its_own_frames() {
    let sim = SimBus::new(SimConfig::default());
    let mut a = sim.port("a");
    let mut b = sim.port("b");
    a.send(&frame(0x181, &[1])).await.unwrap();
    assert_eq!(recv_frame(&mut b).await.frame.raw_id(), 0x181);
    assert!(
        recv_within(&mut a, Duration::from_millis(100))
            .await
            .is_none()
    );
    assert_eq!(a.stats().rx_frames, 0);
    assert_eq!(a.stats().tx_frames, 1);
    assert_eq!(b.stats().rx_frames, 1);
}

#[tokio::test(start_paused = true)]
async fn filters_are_honoured() {
    let sim = SimBus::new(SimConfig::default());
    let mut a = sim.port("a");
    let mut only_0x181 = sim.port("exact");
    let mut tpdo1 = sim.port("range");
    let mut deaf = sim.port("deaf");
    only_0x181.set_filters(&[Filter::standard(0x181)]).unwrap();
    tpdo1
        .set_filters(&[Filter::standard_masked(0x180, 0x780)])
        .unwrap();
    deaf.set_filters(&[]).unwrap();
    for id in [0x181, 0x182, 0x281, 0x080] {
        a.send(&frame(id, &[0])).await.unwrap();
    }
    assert_eq!(recv_frame(&mut only_0x181).await.frame.raw_id(), 0x181);
    assert!(
        recv_within(&mut only_0x181, Duration::from_millis(50))
            .await
            .is_none()
    );
    assert_eq!(recv_frame(&mut tpdo1).await.frame.raw_id(), 0x181);
    assert_eq!(recv_frame(&mut tpdo1).await.frame.raw_id(), 0x182);
    assert!(
        recv_within(&mut tpdo1, Duration::from_millis(50))
            .await
            .is_none()
    );
    assert!(
        recv_within(&mut deaf, Duration::from_millis(50))
            .await
            .is_none()
    );
    assert_eq!(only_0x181.stats().rx_filtered, 3);
    assert_eq!(deaf.stats().rx_filtered, 4);
}

#[tokio::test(start_paused = true)]
async fn dropped_frames_never_reach_the_bus() {
    let config = SimConfig {
        faults: SimFaults {
            drop_probability: 1.0,
            ..SimFaults::default()
        },
        ..SimConfig::default()
    };
    let sim = SimBus::new(config);
    let mut a = sim.port("a");
    let mut b = sim.port("b");
    let mut tap = sim.tap();
    for _ in 0..5 {
        a.send(&frame(0x181, &[1])).await.unwrap();
    }
    assert!(
        recv_within(&mut b, Duration::from_millis(50))
            .await
            .is_none()
    );
    let stats = sim.stats();
    assert_eq!((stats.dropped, stats.frames), (5, 0));
    assert_eq!(stats.busy, Duration::ZERO);
    assert_eq!(a.stats().tx_dropped, 5);
    assert!(tap.try_recv().is_none());
}

#[tokio::test(start_paused = true)]
async fn random_drops_follow_the_probability() {
    let config = SimConfig {
        seed: 7,
        faults: SimFaults {
            drop_probability: 0.3,
            ..SimFaults::default()
        },
        ..SimConfig::default()
    };
    let sim = SimBus::new(config);
    let mut a = sim.port("a");
    let mut b = sim.port("b");
    for _ in 0..1000 {
        a.send(&frame(0x181, &[1])).await.unwrap();
        // Keep the transmit queue short: one frame per clock tick.
        sleep(Duration::from_millis(1)).await;
    }
    let mut received = 0;
    while let Some(Ok(_)) = recv_within(&mut b, Duration::from_millis(10)).await {
        received += 1;
    }
    let dropped = a.stats().tx_dropped;
    assert_eq!(received + dropped, 1000);
    // Binomial(1000, 0.3): 300 ± 14.5 standard deviation.
    assert!((240..=360).contains(&dropped), "dropped {dropped}");
}

#[tokio::test(start_paused = true)]
async fn corrupted_frames_take_bus_time_but_no_one_accepts_them() {
    let config = SimConfig {
        faults: SimFaults {
            corrupt_probability: 1.0,
            ..SimFaults::default()
        },
        ..SimConfig::default()
    };
    let sim = SimBus::new(config);
    let mut a = sim.port("a");
    let mut b = sim.port("b");
    let mut tap = sim.tap();
    let sent = frame(0x123, &[0xDE, 0xAD, 0xBE, 0xEF]);
    a.send(&sent).await.unwrap();
    a.send(&sent).await.unwrap();
    assert!(
        recv_within(&mut b, Duration::from_millis(50))
            .await
            .is_none()
    );
    let stats = sim.stats();
    assert_eq!((stats.frames, stats.corrupted), (2, 2));
    assert_eq!(stats.busy, Duration::from_micros(2 * 81));
    assert_eq!(a.stats().tx_corrupted, 2);
    let record = tap.try_recv().unwrap();
    assert!(record.corrupted);
    assert_eq!(record.frame, sent);
    assert_eq!(record.timestamp, at(78));
}

#[tokio::test(start_paused = true)]
async fn bus_off_period_is_reported_and_blocks_traffic() {
    let config = SimConfig {
        faults: SimFaults {
            bus_off: Some((Duration::from_millis(10), Duration::from_millis(100))),
            ..SimFaults::default()
        },
        ..SimConfig::default()
    };
    let sim = SimBus::new(config);
    let mut a = sim.port("a");
    let mut b = sim.port("b");
    let start = Instant::now();

    a.send(&frame(0x181, &[1])).await.unwrap();
    assert!(recv_frame(&mut b).await.timestamp < at(1000));

    // The bus-off notice arrives at 10 ms.
    let notice = timeout(Duration::from_secs(1), b.recv()).await.unwrap();
    assert!(matches!(notice, Err(Error::BusOff)), "{notice:?}");
    assert_eq!(start.elapsed(), Duration::from_millis(10));
    assert!(matches!(
        a.send(&frame(0x181, &[2])).await,
        Err(Error::BusOff)
    ));

    // Nothing gets through during the bus-off; the restart notice comes at 110 ms.
    let notice = timeout(Duration::from_secs(1), b.recv()).await.unwrap();
    assert!(matches!(notice, Err(Error::Restarted)), "{notice:?}");
    assert_eq!(start.elapsed(), Duration::from_millis(110));
    assert!(matches!(a.recv().await, Err(Error::BusOff)));
    assert!(matches!(a.recv().await, Err(Error::Restarted)));

    a.send(&frame(0x181, &[3])).await.unwrap();
    let rx = recv_frame(&mut b).await;
    assert_eq!(rx.frame.data(), &[3]);
    assert!(rx.timestamp > at(110_000));
    assert_eq!(a.stats().tx_rejected, 1);
}

#[tokio::test(start_paused = true)]
async fn frames_queued_into_a_bus_off_are_lost() {
    let config = SimConfig {
        bitrate: 125_000,
        faults: SimFaults {
            bus_off: Some((Duration::from_micros(500), Duration::from_millis(5))),
            ..SimFaults::default()
        },
        ..SimConfig::default()
    };
    let sim = SimBus::new(config);
    let mut a = sim.port("a");
    let mut b = sim.port("b");
    // At 125 kbit/s the first frame (~1 ms) is still on the wire at 0.5 ms, the others queue.
    for id in [0x100, 0x101, 0x102] {
        a.send(&frame(id, &[0; 8])).await.unwrap();
    }
    assert!(matches!(
        timeout(Duration::from_secs(1), b.recv()).await.unwrap(),
        Err(Error::BusOff)
    ));
    assert!(matches!(
        timeout(Duration::from_secs(1), b.recv()).await.unwrap(),
        Err(Error::Restarted)
    ));
    assert!(
        recv_within(&mut b, Duration::from_millis(50))
            .await
            .is_none()
    );
    assert_eq!(a.stats().tx_dropped, 3);
    assert_eq!(sim.stats().frames, 0);
}

#[tokio::test(start_paused = true)]
async fn extra_delay_postpones_delivery_only() {
    let config = SimConfig {
        faults: SimFaults {
            extra_delay: Duration::from_micros(2500),
            ..SimFaults::default()
        },
        ..SimConfig::default()
    };
    let sim = SimBus::new(config);
    let mut a = sim.port("a");
    let mut b = sim.port("b");
    let start = Instant::now();
    a.send(&frame(0x123, &[0xDE, 0xAD, 0xBE, 0xEF]))
        .await
        .unwrap();
    let rx = recv_frame(&mut b).await;
    assert_eq!(rx.timestamp, at(78 + 2500));
    // Seen no earlier than the clock tick before its time.
    assert!(start.elapsed() >= Duration::from_millis(2));
    assert_eq!(sim.stats().busy, Duration::from_micros(81));
}

#[tokio::test(start_paused = true)]
async fn ideal_links_deliver_instantly_and_carry_fd() {
    let sim = SimBus::new(SimConfig::ideal_fd("vcan1"));
    let mut plant = sim.port("plant");
    let mut encoder = sim.port("encoder");
    sleep(Duration::from_millis(3)).await;
    let truth = Frame::fd(StandardId::new(0x010).unwrap(), &[7; 24]).unwrap();
    plant.send(&truth).await.unwrap();
    let rx = encoder.try_recv().expect("delivered at once").unwrap();
    assert_eq!(rx.frame, truth);
    assert_eq!(rx.timestamp, at(3000));
    assert_eq!(sim.stats().busy, Duration::ZERO);

    let classic = SimBus::new(SimConfig::default());
    let mut port = classic.port("p");
    assert!(matches!(
        port.send(&truth).await,
        Err(Error::Unsupported(_))
    ));
}

#[tokio::test(start_paused = true)]
async fn fd_frames_use_the_data_bitrate() {
    let config = SimConfig {
        fd: true,
        bitrate: 1_000_000,
        data_bitrate: 5_000_000,
        ..SimConfig::default()
    };
    let sim = SimBus::new(config);
    let mut a = sim.port("a");
    let mut b = sim.port("b");
    let fd = Frame::fd(StandardId::new(0x181).unwrap(), &[0; 8]).unwrap();
    a.send(&fd).await.unwrap();
    let rx = recv_frame(&mut b).await;
    let on_bus = fd.transmission_time(1_000_000, 5_000_000);
    assert_eq!(
        rx.timestamp,
        Timestamp::new(EPOCH + on_bus - Duration::from_micros(3))
    );
    assert_eq!(sim.stats().busy, on_bus);
}

#[tokio::test(start_paused = true)]
async fn lagging_receivers_overrun_without_blocking_the_bus() {
    let config = SimConfig {
        rx_capacity: 4,
        tx_capacity: 64,
        ..SimConfig::default()
    };
    let sim = SimBus::new(config);
    let mut a = sim.port("a");
    let mut lazy = sim.port("lazy");
    let mut eager = sim.port("eager");
    let reader = tokio::spawn(async move {
        let mut count = 0;
        while recv_within(&mut eager, Duration::from_millis(20))
            .await
            .is_some()
        {
            count += 1;
        }
        count
    });
    for index in 0..10u8 {
        a.send(&frame(0x181, &[index])).await.unwrap();
    }
    assert_eq!(reader.await.unwrap(), 10);
    assert_eq!(lazy.stats().rx_overruns, 6);
    assert_eq!(lazy.stats().rx_frames, 4);
    // The oldest four are kept.
    assert_eq!(recv_frame(&mut lazy).await.frame.data(), &[0]);
}

#[tokio::test(start_paused = true)]
async fn a_full_transmit_queue_refuses_frames() {
    let config = SimConfig {
        tx_capacity: 2,
        ..SimConfig::default()
    };
    let sim = SimBus::new(config);
    let mut a = sim.port("a");
    let _b = sim.port("b");
    let results: Vec<bool> = {
        let mut results = Vec::new();
        for _ in 0..4 {
            results.push(a.send(&frame(0x181, &[])).await.is_ok());
        }
        results
    };
    assert_eq!(results, [true, true, false, false]);
    assert!(matches!(
        a.send(&frame(0x181, &[])).await,
        Err(Error::TxQueueFull)
    ));
    assert_eq!(a.stats().tx_rejected, 3);
}

#[tokio::test(start_paused = true)]
async fn recv_is_cancel_safe() {
    let sim = SimBus::new(SimConfig::default());
    let mut a = sim.port("a");
    let mut b = sim.port("b");
    let sender = tokio::spawn(async move {
        for index in 0..50u8 {
            a.send(&frame(0x200, &[index])).await.unwrap();
            sleep(Duration::from_micros(700)).await;
        }
        a
    });
    let mut seen = Vec::new();
    let mut timeouts = 0;
    while seen.len() < 50 {
        tokio::select! {
            rx = b.recv() => seen.push(rx.unwrap().frame.data()[0]),
            () = sleep(Duration::from_micros(300)) => timeouts += 1,
        }
    }
    let _a = sender.await.unwrap();
    assert_eq!(seen, (0..50).collect::<Vec<u8>>());
    assert!(timeouts > 0);
}

#[tokio::test(start_paused = true)]
async fn tap_sees_every_frame_with_receiver_timestamps() {
    let sim = SimBus::new(SimConfig::default());
    let mut tap = sim.tap();
    let mut a = sim.port("a");
    let mut b = sim.port("b");
    a.send(&frame(0x080, &[1])).await.unwrap();
    b.send(&frame(0x181, &[2])).await.unwrap();
    let on_b = recv_frame(&mut b).await;
    let on_a = recv_frame(&mut a).await;
    let first = tap.recv().await.unwrap();
    let second = tap.recv().await.unwrap();
    assert_eq!((first.frame, first.sender), (frame(0x080, &[1]), 0));
    assert_eq!((second.frame, second.sender), (frame(0x181, &[2]), 1));
    assert_eq!(first.timestamp, on_b.timestamp);
    assert_eq!(second.timestamp, on_a.timestamp);
    assert!(!first.corrupted && !second.corrupted);
}

#[tokio::test(start_paused = true)]
async fn shutdown_closes_every_port() {
    let sim = SimBus::new(SimConfig::default());
    let mut a = sim.port("a");
    let waiter = tokio::spawn(async move { a.recv().await });
    sleep(Duration::from_millis(5)).await;
    sim.shutdown();
    let result = waiter.await.unwrap();
    assert!(matches!(result, Err(ref e) if e.is_fatal()), "{result:?}");
    let mut b = sim.port("b");
    assert!(matches!(b.send(&frame(1, &[])).await, Err(Error::Closed)));
}

/// A SYNC-driven cycle with faults: controller, drive and two encoders, 200 cycles.
async fn scenario(seed: u64) -> (Vec<(Timestamp, Frame)>, bus::sim::SimStats) {
    let config = SimConfig {
        seed,
        faults: SimFaults {
            drop_probability: 0.05,
            corrupt_probability: 0.02,
            delay_jitter: Duration::from_micros(40),
            ..SimFaults::default()
        },
        ..SimConfig::default()
    };
    let sim = SimBus::new(config);
    let mut tap = sim.tap();
    let mut controller = sim.port("controller");
    let mut nodes = Vec::new();
    for (node, answers) in [
        (1u16, vec![0x181u16, 0x281]),
        (2, vec![0x182]),
        (3, vec![0x183]),
    ] {
        let mut port = sim.port(format!("node{node}"));
        port.set_filters(&[Filter::standard(0x080), Filter::standard(0x201)])
            .unwrap();
        nodes.push(tokio::spawn(async move {
            let mut value = 0u8;
            loop {
                match port.recv().await {
                    Ok(rx) if rx.frame.raw_id() == 0x080 => {
                        for &id in &answers {
                            value = value.wrapping_add(rx.frame.data()[0]);
                            let _ = port.send(&frame(id, &[value, node as u8])).await;
                        }
                    }
                    Ok(_) => {}
                    Err(error) if error.is_fatal() => return,
                    Err(_) => {}
                }
            }
        }));
    }
    let start = Instant::now();
    for cycle in 0..200u32 {
        tokio::time::sleep_until(start + Duration::from_millis(10) * cycle).await;
        let counter = (cycle % 240 + 1) as u8;
        controller.send(&frame(0x080, &[counter])).await.unwrap();
        // Collect for 5 ms, then command.
        let deadline = tokio::time::sleep(Duration::from_millis(5));
        tokio::pin!(deadline);
        let mut sum = 0u32;
        loop {
            tokio::select! {
                rx = controller.recv() => {
                    if let Ok(rx) = rx {
                        sum += u32::from(rx.frame.data()[0]);
                    }
                }
                () = &mut deadline => break,
            }
        }
        controller
            .send(&frame(0x201, &sum.to_le_bytes()))
            .await
            .unwrap();
    }
    sleep(Duration::from_millis(20)).await;
    let stats = sim.stats();
    sim.shutdown();
    for node in nodes {
        node.await.unwrap();
    }
    let mut log = Vec::new();
    while let Some(record) = tap.recv().await {
        log.push((record.timestamp, record.frame));
    }
    (log, stats)
}

#[test]
fn same_seed_same_run_bit_for_bit() {
    let run = |seed| {
        tokio::runtime::Builder::new_current_thread()
            .enable_all()
            .start_paused(true)
            .build()
            .unwrap()
            .block_on(scenario(seed))
    };
    let (first, first_stats) = run(42);
    let (second, second_stats) = run(42);
    let (other, _) = run(43);
    // SYNC + 4 answers + command per cycle, less drops: most of 1200 frames.
    assert!(first.len() > 1000, "{} frames", first.len());
    assert_eq!(first, second);
    assert_eq!(first_stats, second_stats);
    assert!(first_stats.dropped > 0 && first_stats.corrupted > 0);
    assert_ne!(first, other);
    assert!(first_stats.load() > 0.01 && first_stats.load() < 0.2);
}

#[tokio::test(start_paused = true)]
async fn absurd_fault_settings_do_not_panic() {
    let config = SimConfig {
        lookahead: Duration::MAX,
        faults: SimFaults {
            drop_probability: f64::NAN,
            corrupt_probability: -3.0,
            extra_delay: Duration::MAX,
            delay_jitter: Duration::MAX,
            bus_off: Some((Duration::MAX, Duration::MAX)),
        },
        ..SimConfig::default()
    };
    let sim = SimBus::new(config);
    let mut a = sim.port("a");
    let mut b = sim.port("b");
    a.send(&frame(0x100, &[1])).await.unwrap();
    // Delivered some ten years from now: not within a second.
    assert!(recv_within(&mut b, Duration::from_secs(1)).await.is_none());
    assert_eq!(sim.stats().frames, 1);
}

#[tokio::test(start_paused = true)]
async fn without_lookahead_frames_wait_for_the_clock() {
    let config = SimConfig {
        lookahead: Duration::ZERO,
        ..SimConfig::default()
    };
    let sim = SimBus::new(config);
    let mut a = sim.port("a");
    let mut b = sim.port("b");
    let start = Instant::now();
    a.send(&frame(0x123, &[0xDE, 0xAD, 0xBE, 0xEF]))
        .await
        .unwrap();
    let rx = recv_frame(&mut b).await;
    // Exact timestamp, but seen only once the (millisecond) clock has passed it.
    assert_eq!(rx.timestamp, at(78));
    assert!(start.elapsed() >= Duration::from_micros(78));
}

#[tokio::test(start_paused = true)]
async fn any_bus_wraps_a_sim_port() {
    let sim = SimBus::new(SimConfig::default());
    let mut a = bus::AnyBus::from(sim.port("a"));
    let mut b = bus::AnyBus::from(sim.port("b"));
    assert_eq!(a.name(), "a");
    b.set_filters(&[Filter::standard(0x181)]).unwrap();
    a.send(&frame(0x180, &[0])).await.unwrap();
    a.send(&frame(0x181, &[1])).await.unwrap();
    let rx = timeout(Duration::from_secs(1), b.recv())
        .await
        .unwrap()
        .unwrap();
    assert_eq!(rx.frame.raw_id(), 0x181);
}

/// A transport with only the required methods: `recv_if_ready` is the trait's default.
struct Plain(SimPort);

impl Bus for Plain {
    async fn send(&mut self, frame: &Frame) -> Result<(), Error> {
        self.0.send(frame).await
    }

    async fn recv(&mut self) -> Result<Received, Error> {
        self.0.recv().await
    }

    fn set_filters(&mut self, filters: &[Filter]) -> Result<(), Error> {
        self.0.set_filters(filters)
    }

    fn name(&self) -> &str {
        self.0.name()
    }

    fn now(&self) -> Timestamp {
        self.0.now()
    }
}

#[tokio::test(start_paused = true)]
async fn recv_if_ready_takes_what_is_waiting_and_never_waits() {
    let link = SimBus::new(SimConfig::ideal_fd("vcan1"));
    let mut drive = link.port("drive");
    let mut fast = link.port("fast");
    let mut plain = Plain(link.port("plain"));
    for byte in 0..2 {
        drive.send(&frame(0x010, &[byte])).await.unwrap();
    }
    let mut got = (Vec::new(), Vec::new());
    while let Some(item) = fast.recv_if_ready().await {
        got.0.push(item.unwrap().frame.data()[0]);
    }
    while let Some(item) = plain.recv_if_ready().await {
        got.1.push(item.unwrap().frame.data()[0]);
    }
    assert_eq!(got, (vec![0, 1], vec![0, 1]));
    // Nothing waiting: `None` at once, without the clock moving.
    let before = Instant::now();
    assert!(plain.recv_if_ready().await.is_none());
    assert!(fast.recv_if_ready().await.is_none());
    assert_eq!(Instant::now(), before);
}

#[tokio::test(start_paused = true)]
async fn a_timed_bus_and_an_ideal_link_run_side_by_side() {
    let control = SimBus::new(SimConfig::classic("vcan0", 1_000_000));
    let plant = SimBus::new(SimConfig::ideal_fd("vcan1"));
    let mut drive_plant = plant.port("drive");
    let mut encoder_plant = plant.port("encoder");
    let mut encoder_control = control.port("encoder");
    let mut controller = control.port("controller");
    // The plant publishes the truth every millisecond; the encoder answers SYNC with the latest.
    let physics = tokio::spawn(async move {
        for step in 0..30u8 {
            let truth = Frame::fd(StandardId::new(0x010).unwrap(), &[step; 16]).unwrap();
            drive_plant.send(&truth).await.unwrap();
            sleep(Duration::from_millis(1)).await;
        }
    });
    let encoder = tokio::spawn(async move {
        let mut latest = 0u8;
        let mut answered = 0;
        while answered < 3 {
            tokio::select! {
                truth = encoder_plant.recv() => latest = truth.unwrap().frame.data()[0],
                sync = encoder_control.recv() => {
                    let _ = sync.unwrap();
                    encoder_control.send(&frame(0x182, &[latest])).await.unwrap();
                    answered += 1;
                }
            }
        }
    });
    let mut readings = Vec::new();
    for cycle in 0..3u32 {
        tokio::time::sleep_until(Instant::now() + Duration::from_millis(10)).await;
        controller
            .send(&frame(0x080, &[cycle as u8 + 1]))
            .await
            .unwrap();
        let rx = recv_frame(&mut controller).await;
        readings.push(rx.frame.data()[0]);
    }
    encoder.await.unwrap();
    physics.await.unwrap();
    // SYNC at 10, 20, 30 ms: the encoder has seen the truth published at 10, 20, 29 ms.
    assert_eq!(readings, [10, 20, 29]);
}
