//! `controller probe`: find the CANopen nodes on a bus, say what they are, and compare the
//! configured ones with the configuration.
//!
//! Reads only: one paced sweep of device-type requests finds the nodes (every node ID with
//! `--all`), then identity, name and versions, heartbeat time and every PDO's parameters are
//! read from all of them in parallel ([`crate::scan`]). `--plan` adds the commissioning plan
//! of each configured node and, read against what the node holds now, the writes `controller
//! run` would make: the boot's own configuration step run as a preview. It never writes,
//! never starts a node and never enables a drive.

use std::path::PathBuf;
use std::process::ExitCode;
use std::time::Duration;

use bus::{Bus, Frame};
use protocol::catalogue::Message;
use protocol::od::{self, Index, ObjectAddr, pdo_communication};
use protocol::pdo::PdoCobIdEntry;
use protocol::sdo::SdoData;
use tokio::time::{Instant, sleep_until};

use super::{Failure, load_config};
use crate::commission::{self, NodePlan, Setting};
use crate::master::boot;
use crate::master::configure::{Configure, ConfigureError};
use crate::master::sdo::SdoClient;
use crate::scan::{NodeReport, Read, ScanConfig, Scanner};

/// Arguments of `controller probe`.
#[derive(Debug, Clone, clap::Args)]
pub struct Args {
    /// CAN interface (overrides `bus.control`).
    #[arg(long, value_name = "IF")]
    pub iface: Option<String>,
    /// Rig configuration (TOML).
    #[arg(long, value_name = "FILE")]
    pub config: Option<PathBuf>,
    /// Scan every node ID 1..=127, not just the configured ones.
    #[arg(long)]
    pub all: bool,
    /// Print each configured node's commissioning plan and the writes it would take now.
    #[arg(long)]
    pub plan: bool,
    /// SDO timeout per request, in ms.
    #[arg(long, default_value_t = 100)]
    pub timeout_ms: u64,
}

/// Run `controller probe`.
///
/// # Errors
/// Bad usage or configuration (exit code 2); an unusable interface (exit code 1). Mismatches
/// with the configuration exit 1 after the report.
pub fn run(args: Args) -> Result<ExitCode, Failure> {
    let mut config = load_config(args.config.as_deref())?;
    if let Some(iface) = &args.iface {
        config.bus.control = iface.clone();
    }
    let facts = super::run::device_facts(&config)?;
    let plan = crate::plan::plan(&config).map_err(Failure::usage)?;
    let runtime = tokio::runtime::Builder::new_current_thread()
        .enable_all()
        .build()
        .map_err(Failure::runtime)?;
    runtime.block_on(async move {
        let mut bus = super::run::open(&config.bus.control)?;
        let timeout = Duration::from_millis(args.timeout_ms);
        let started = Instant::now();
        let nodes = scan(&mut bus, &config, args.all, timeout).await?;
        let elapsed = started.elapsed();
        let mut mismatches = Vec::new();
        for (id, report) in &nodes {
            print_node(*id, report);
        }
        println!(
            "probe: {} node(s) found in {:.3} s",
            nodes.len(),
            elapsed.as_secs_f64()
        );
        let cat = &config.catalogue;
        let configured = [
            (cat.nodes.drive, "drive (CiA 402)", 402u32),
            (cat.nodes.cart_encoder, "cart encoder (CiA 406)", 406),
            (
                cat.nodes.pendulum_encoder,
                "pendulum encoder (CiA 406)",
                406,
            ),
        ];
        for (node, what, profile) in configured {
            match nodes.iter().find(|(n, _)| *n == node.get()) {
                None => mismatches.push(format!(
                    "node {}: configured as {what} but did not answer",
                    node.get()
                )),
                Some((_, r)) => match r.u32(od::DEVICE_TYPE.sub(0)) {
                    Some(t) if t & 0xFFFF == profile => {}
                    Some(t) => mismatches.push(format!(
                        "node {}: configured as {what} but reports profile CiA {}",
                        node.get(),
                        t & 0xFFFF
                    )),
                    None => mismatches.push(format!(
                        "node {}: configured as {what} but its device type is unreadable",
                        node.get()
                    )),
                },
            }
        }
        if args.plan {
            for node_plan in boot::plans(&config, &plan, &facts) {
                if !nodes.iter().any(|(n, _)| *n == node_plan.node.get()) {
                    continue;
                }
                let writes = preview(&mut bus, &config, &node_plan, timeout).await?;
                print_plan(&node_plan, &writes);
            }
        }
        if mismatches.is_empty() {
            println!("probe: every configured node answers with the expected profile");
            Ok(ExitCode::SUCCESS)
        } else {
            println!("probe: {} mismatch(es):", mismatches.len());
            for m in &mismatches {
                println!("  - {m}");
            }
            Ok(ExitCode::from(1))
        }
    })
}

/// Scan the bus: every node found, with what was read from it.
///
/// # Errors
/// A bus failure.
pub async fn scan<B: Bus>(
    bus: &mut B,
    config: &rig::Config,
    all: bool,
    timeout: Duration,
) -> Result<Vec<(u8, NodeReport)>, Failure> {
    let n = &config.catalogue.nodes;
    let only: Option<Vec<u8>> = (!all).then(|| {
        vec![
            n.drive.get(),
            n.cart_encoder.get(),
            n.pendulum_encoder.get(),
        ]
    });
    let scan_config = ScanConfig {
        timeout,
        ..ScanConfig::default()
    };
    let started = Instant::now();
    let since = || Instant::now().saturating_duration_since(started);
    let mut scanner = Scanner::new(scan_config, Duration::ZERO);
    if let Some(only) = &only {
        scanner.restrict(only);
    }
    let bus_error = |e: bus::Error| Failure::runtime(anyhow::anyhow!("{e}"));
    loop {
        let frames: Vec<Frame> = scanner.poll(since());
        for frame in &frames {
            bus.send(frame).await.map_err(bus_error)?;
        }
        if scanner.is_done() {
            break;
        }
        let deadline = started + scanner.next_deadline().unwrap_or(since());
        tokio::select! {
            r = bus.recv() => {
                let r = r.map_err(bus_error)?;
                for frame in scanner.handle::<Frame>(since(), &r.frame) {
                    bus.send(&frame).await.map_err(bus_error)?;
                }
            }
            () = sleep_until(deadline) => {}
        }
    }
    Ok(scanner
        .found()
        .filter(|(id, _)| *id != n.master.get())
        .map(|(id, r)| (id, r.clone()))
        .collect())
}

fn print_node(id: u8, r: &NodeReport) {
    let device_type = r.u32(od::DEVICE_TYPE.sub(0));
    let text = |addr: ObjectAddr| r.text(addr).unwrap_or_else(|| "—".into());
    println!(
        "node {id:3}: {} — device type {} (CiA {}), vendor {}, product {}, revision {}, serial {}",
        text(ObjectAddr::new(0x1008, 0)),
        hex(device_type),
        device_type.map_or("?".into(), |t| (t & 0xFFFF).to_string()),
        hex(r.u32(od::IDENTITY_VENDOR_ID)),
        hex(r.u32(od::IDENTITY_PRODUCT_CODE)),
        hex(r.u32(od::IDENTITY_REVISION)),
        hex(r.u32(od::IDENTITY_SERIAL)),
    );
    println!(
        "          hardware {}, software {}, heartbeat {} ms",
        text(ObjectAddr::new(0x1009, 0)),
        text(ObjectAddr::new(0x100A, 0)),
        r.u32(od::PRODUCER_HEARTBEAT_TIME.sub(0))
            .map_or("—".into(), |v| v.to_string())
    );
    for (name, comm, map) in (1..=4u16)
        .filter_map(|n| {
            Some((
                format!("RPDO{n}"),
                Index::rpdo_communication(n)?,
                Index::rpdo_mapping(n)?,
            ))
        })
        .chain((1..=4u16).filter_map(|n| {
            Some((
                format!("TPDO{n}"),
                Index::tpdo_communication(n)?,
                Index::tpdo_mapping(n)?,
            ))
        }))
    {
        let Some(cob) = r.u32(comm.sub(pdo_communication::COB_ID)) else {
            continue;
        };
        let entry = PdoCobIdEntry(cob);
        let count = r.u32(map.sub(0)).unwrap_or(0);
        let entries: Vec<String> = (1..=count.min(8) as u8)
            .map(|s| r.u32(map.sub(s)).map_or("?".into(), |e| format!("{e:08X}")))
            .collect();
        println!(
            "          {name}: 0x{:03X}{} type {} timer {} ms [{}]",
            cob & 0x7FF,
            if entry.is_valid() { "" } else { " (disabled)" },
            r.u32(comm.sub(pdo_communication::TRANSMISSION_TYPE))
                .map_or("?".into(), |v| v.to_string()),
            r.u32(comm.sub(pdo_communication::EVENT_TIMER))
                .map_or("—".into(), |v| v.to_string()),
            entries.join(" ")
        );
    }
    for (addr, read) in &r.reads {
        if let Read::Failed(why) = read {
            println!("          0x{:04X}:{:02X}: {why}", addr.index.0, addr.sub);
        }
    }
}

/// What commissioning `plan` would write into its node now: the configure step's own
/// conversation as a preview ([`Configure::preview`]), its reads answered by the node and its
/// writes kept, so nothing reaches the node but uploads.
async fn preview<B: Bus>(
    bus: &mut B,
    config: &rig::Config,
    plan: &NodePlan,
    timeout: Duration,
) -> Result<Result<Vec<(ObjectAddr, SdoData)>, commission::CommissionError>, Failure> {
    let mut step = Configure::preview(plan.clone(), 0);
    let ended = converse(bus, &config.catalogue, &mut step, timeout)
        .await
        .map_err(|e| Failure::runtime(anyhow::anyhow!("{e}")))?;
    match ended {
        Ok(_) => Ok(Ok(step.writes().to_vec())),
        Err(ConfigureError::Commission(e)) => Ok(Err(e)),
        Err(ConfigureError::Sdo(e)) => Err(Failure::runtime(anyhow::anyhow!(
            "node {}: {e}",
            plan.node.get()
        ))),
    }
}

/// Run the configuration step `step` to its end over `bus`, with the master's SDO client
/// driven by tokio's clock. Frames other than SDO answers are dropped: nothing else concerns
/// a conversation run on its own (the probe starts no node).
///
/// # Errors
/// A bus failure.
pub async fn converse<B: Bus>(
    bus: &mut B,
    catalogue: &protocol::catalogue::Catalogue,
    step: &mut Configure,
    timeout: Duration,
) -> Result<Result<commission::Tally, ConfigureError>, bus::Error> {
    let started = Instant::now();
    let since = || Instant::now().saturating_duration_since(started);
    let mut sdo = SdoClient::new(timeout);
    let mut frames: Vec<Frame> = Vec::new();
    let mut ended = step.start(Duration::ZERO, &mut sdo, &mut frames);
    loop {
        for frame in frames.drain(..) {
            bus.send(&frame).await?;
        }
        if let Some(ended) = ended {
            return Ok(ended);
        }
        let mut done = Vec::new();
        let deadline = started + sdo.next_deadline().unwrap_or(Duration::ZERO);
        tokio::select! {
            r = bus.recv() => {
                let r = r?;
                if let Message::SdoResponse { node, .. } = catalogue.classify(&r.frame) {
                    done.extend(sdo.on_response(since(), node, r.frame.data(), &mut frames));
                }
            }
            () = sleep_until(deadline) => sdo.poll(since(), &mut frames, &mut done),
        }
        for d in &done {
            if ended.is_none() {
                ended = step.on_done(since(), d, &mut sdo, &mut frames);
            }
        }
    }
}

fn print_plan(
    plan: &NodePlan,
    writes: &Result<Vec<(ObjectAddr, SdoData)>, commission::CommissionError>,
) {
    println!("plan of node {}:", plan.node.get());
    for setting in &plan.settings {
        match setting {
            Setting::Value { addr, value, name } | Setting::Command { addr, value, name } => {
                println!(
                    "  0x{:04X}:{:02X} {name} = {}",
                    addr.index.0,
                    addr.sub,
                    commission::show(value.as_bytes())
                );
            }
            Setting::Pdo(p) => println!(
                "  {:?}PDO{}: COB-ID 0x{:03X}, type {}, timer {} ms, [{}]",
                p.direction,
                p.number,
                p.cob_id.raw(),
                p.transmission_type,
                p.event_timer_ms,
                p.entries
                    .iter()
                    .map(|e| format!("{:08X}", e.0))
                    .collect::<Vec<_>>()
                    .join(" ")
            ),
            Setting::Disable { direction, number } => {
                println!("  {direction:?}PDO{number}: disabled")
            }
        }
    }
    match writes {
        Ok(w) if w.is_empty() => println!("  the node holds its plan: nothing to write"),
        Ok(w) => {
            println!("  {} write(s) to bring it there:", w.len());
            for (addr, value) in w {
                println!(
                    "    0x{:04X}:{:02X} ← {}",
                    addr.index.0,
                    addr.sub,
                    commission::show(value.as_bytes())
                );
            }
        }
        Err(e) => println!("  the plan cannot be applied: {e}"),
    }
}

fn hex(v: Option<u32>) -> String {
    v.map_or_else(|| "—".into(), |v| format!("0x{v:08X}"))
}
