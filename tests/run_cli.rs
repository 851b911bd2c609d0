//! `controller run`'s real-time options as a program: what it asks of the kernel is applied
//! before the bus is opened and said in one line; what it cannot have is an error.

use std::process::{Command, Output};

fn controller(args: &[&str]) -> Output {
    Command::new(env!("CARGO_BIN_EXE_controller"))
        .args(args)
        .output()
        .expect("run controller")
}

fn stderr(out: &Output) -> String {
    String::from_utf8_lossy(&out.stderr).into_owned()
}

#[test]
fn a_priority_outside_sched_fifo_is_a_usage_error() {
    for priority in ["0", "100"] {
        let out = controller(&["run", "--iface", "nosuchcan0", "--realtime", priority]);
        assert_eq!(out.status.code(), Some(2), "{}", stderr(&out));
        let line = format!("--realtime {priority}: expected a SCHED_FIFO priority 1..=99");
        assert!(stderr(&out).contains(&line), "{}", stderr(&out));
    }
}

#[test]
fn a_cpu_without_realtime_is_a_usage_error() {
    let out = controller(&["run", "--iface", "nosuchcan0", "--cpu", "0"]);
    assert_eq!(out.status.code(), Some(2), "{}", stderr(&out));
    assert!(stderr(&out).contains("--realtime"), "{}", stderr(&out));
}

#[test]
fn real_time_is_applied_before_the_bus_is_opened_or_refused_with_its_reason() {
    let out = controller(&[
        "run",
        "--iface",
        "nosuchcan0",
        "--realtime",
        "5",
        "--cpu",
        "0",
    ]);
    let text = stderr(&out);
    // As root (or with the capabilities) the kernel grants it and the bus is what fails; a
    // user without them gets the privilege named. Exit 1 either way, one reason.
    assert_eq!(out.status.code(), Some(1), "{text}");
    let granted = text.contains("real-time: SCHED_FIFO priority 5, memory locked, on CPU 0");
    let refused = text.contains("needs root");
    assert!(granted ^ refused, "{text}");
    if granted {
        assert!(
            text.contains("nosuchcan0"),
            "the bus was not tried after it: {text}"
        );
    }
}

#[test]
fn a_rig_block_outside_the_node_ids_is_a_usage_error() {
    // Block 50 would put the drive at node 1 + 3·50 = 151.
    let out = controller(&["run", "--iface", "nosuchcan0", "--rig", "50"]);
    let text = stderr(&out);
    assert_eq!(out.status.code(), Some(2), "{text}");
    assert!(text.contains("--rig 50: "), "{text}");
    assert!(text.contains("drive"), "{text}");
}
