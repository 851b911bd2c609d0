//! `controller probe`: find the CANopen nodes on a bus and compare them with the configuration.
//!
//! Reads only: device type (0x1000), identity (0x1018), supported drive modes (0x6502) and the
//! PDO mappings, by expedited SDO upload with a short timeout. It never starts a node and never
//! enables a drive.

use std::path::PathBuf;
use std::process::ExitCode;
use std::time::Duration;

use bus::{Bus, Frame};
use protocol::NodeId;
use protocol::catalogue::{Catalogue, Message, PdoSettings};
use protocol::od::{self, Index, ObjectAddr};
use protocol::pdo::MappingEntry;
use protocol::sdo::SdoData;
use tokio::time::{Instant, sleep_until};

use super::{Failure, load_config};
use crate::master::sdo::{SdoClient, SdoError, Transfer};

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
    /// SDO timeout per request, in ms.
    #[arg(long, default_value_t = 50)]
    pub timeout_ms: u64,
}

/// What one node told us.
#[derive(Debug, Default)]
struct Found {
    device_type: u32,
    identity: [Option<u32>; 4],
    drive_modes: Option<u32>,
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
    let runtime = tokio::runtime::Builder::new_current_thread()
        .enable_all()
        .build()
        .map_err(Failure::runtime)?;
    runtime.block_on(async move {
        #[cfg(target_os = "linux")]
        let mut bus =
            bus::socketcan::SocketCanBus::open(&config.bus.control, false).map_err(|e| {
                Failure::runtime(anyhow::anyhow!("--iface {}: {e}", config.bus.control))
            })?;
        #[cfg(not(target_os = "linux"))]
        let mut bus: bus::sim::SimPort = return Err(Failure::usage(anyhow::anyhow!(
            "probe needs SocketCAN (Linux)"
        )));
        let mismatches = probe(
            &mut bus,
            &config,
            args.all,
            Duration::from_millis(args.timeout_ms),
        )
        .await?;
        if mismatches.is_empty() {
            println!("probe: every configured node matches the configuration");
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

/// Probe the bus; returns the list of mismatches with the configuration.
///
/// # Errors
/// A bus failure.
pub async fn probe<B: Bus>(
    bus: &mut B,
    config: &rig::Config,
    all: bool,
    timeout: Duration,
) -> Result<Vec<String>, Failure> {
    let cat = &config.catalogue;
    let n = &cat.nodes;
    let expected: [(NodeId, &str, u16); 3] = [
        (n.drive, "drive (CiA 402)", 402),
        (n.cart_encoder, "cart encoder (CiA 406)", 406),
        (n.pendulum_encoder, "pendulum encoder (CiA 406)", 406),
    ];
    let ids: Vec<NodeId> = if all {
        (1..=127)
            .filter_map(NodeId::new)
            .filter(|id| *id != n.master)
            .collect()
    } else {
        expected.iter().map(|e| e.0).collect()
    };
    let mut mismatches = Vec::new();
    for id in ids {
        let mut sdo = Sdo {
            bus: &mut *bus,
            catalogue: cat,
            timeout,
        };
        let found = match read_node(&mut sdo, id).await {
            Ok(f) => Some(f),
            Err(ProbeError::Sdo(SdoError::Timeout { .. })) => None,
            Err(ProbeError::Bus(source)) => {
                return Err(Failure::runtime(anyhow::anyhow!(
                    "{}: {source}",
                    bus.name()
                )));
            }
            Err(e) => {
                println!("node {:3}: {e}", id.get());
                None
            }
        };
        let want = expected.iter().find(|e| e.0 == id);
        match (&found, want) {
            (None, Some((_, what, _))) => mismatches.push(format!(
                "node {}: configured as {what} but did not answer",
                id.get()
            )),
            (None, None) => {}
            (Some(f), _) => {
                let profile = (f.device_type & 0xFFFF) as u16;
                println!(
                    "node {:3}: device type 0x{:08X} (CiA {profile}), vendor {}, product {}, revision {}, serial {}{}",
                    id.get(),
                    f.device_type,
                    hex(f.identity[0]),
                    hex(f.identity[1]),
                    hex(f.identity[2]),
                    hex(f.identity[3]),
                    f.drive_modes
                        .map(|m| format!(", drive modes 0x{m:08X} [{}]", modes(m)))
                        .unwrap_or_default()
                );
                if let Some((_, what, want_profile)) = want {
                    if profile != *want_profile {
                        mismatches.push(format!(
                            "node {}: configured as {what} but reports profile CiA {profile}",
                            id.get()
                        ));
                    }
                    let mut sdo = Sdo {
                        bus: &mut *bus,
                        catalogue: cat,
                        timeout,
                    };
                    let pdos: Vec<(&str, Index, &PdoSettings)> = if *want_profile == 402 {
                        vec![
                            ("TPDO1", od::TPDO1_MAPPING, &cat.drive_tpdo1),
                            ("TPDO2", od::TPDO2_MAPPING, &cat.drive_tpdo2),
                            ("RPDO1", od::RPDO1_MAPPING, &cat.drive_rpdo1),
                        ]
                    } else if id == n.cart_encoder {
                        vec![("TPDO1", od::TPDO1_MAPPING, &cat.cart_encoder_tpdo1)]
                    } else {
                        vec![("TPDO1", od::TPDO1_MAPPING, &cat.pendulum_encoder_tpdo1)]
                    };
                    for (name, index, settings) in pdos {
                        match read_mapping(&mut sdo, id, index).await {
                            Ok(have) => {
                                let want: Vec<u32> =
                                    settings.mapping.entries().iter().map(|e| e.0).collect();
                                let shown = |v: &[u32]| {
                                    v.iter()
                                        .map(|e| format!("{e:08X}"))
                                        .collect::<Vec<_>>()
                                        .join(" ")
                                };
                                println!(
                                    "          {name} mapping {} (expected {})",
                                    shown(&have),
                                    shown(&want)
                                );
                                if have != want {
                                    mismatches.push(format!(
                                        "node {}: {name} mapping is [{}], the configuration expects [{}]",
                                        id.get(),
                                        shown(&have),
                                        shown(&want)
                                    ));
                                }
                            }
                            Err(e) => mismatches
                                .push(format!("node {}: {name} mapping unreadable: {e}", id.get())),
                        }
                    }
                }
            }
        }
    }
    Ok(mismatches)
}

/// Why a probe transfer failed.
#[derive(Debug, thiserror::Error)]
enum ProbeError {
    #[error("{0}")]
    Sdo(SdoError),
    #[error("{0}")]
    Bus(bus::Error),
}

/// Expedited SDO transfers one at a time over a bus: the master's sans-I/O client, driven here
/// by the bus and tokio's clock. Frames other than the answer are dropped (the probe starts
/// nothing, so nothing else concerns it).
struct Sdo<'a, B: Bus> {
    bus: &'a mut B,
    catalogue: &'a Catalogue,
    timeout: Duration,
}

impl<B: Bus> Sdo<'_, B> {
    /// Run `transfer` to its end: the value read (`None` for a write).
    async fn transfer(&mut self, transfer: Transfer) -> Result<Option<SdoData>, ProbeError> {
        let started = Instant::now();
        let since = || Instant::now().saturating_duration_since(started);
        let mut client = SdoClient::new(self.timeout);
        let mut frames: Vec<Frame> = Vec::new();
        let mut done = Vec::new();
        client.submit(Duration::ZERO, 0, transfer, &mut frames);
        loop {
            for frame in frames.drain(..) {
                self.bus.send(&frame).await.map_err(ProbeError::Bus)?;
            }
            if let Some(d) = done.pop() {
                let d: crate::master::sdo::Done = d;
                return d.outcome.map_err(ProbeError::Sdo);
            }
            let deadline = started + client.next_deadline().unwrap_or(Duration::ZERO);
            tokio::select! {
                r = self.bus.recv() => {
                    let r = r.map_err(ProbeError::Bus)?;
                    if let Message::SdoResponse { node, response } = self.catalogue.classify(&r.frame) {
                        done.extend(client.on_response(since(), node, &response, &mut frames));
                    }
                }
                () = sleep_until(deadline) => client.poll(since(), &mut frames, &mut done),
            }
        }
    }

    async fn upload(&mut self, node: NodeId, addr: ObjectAddr) -> Result<SdoData, ProbeError> {
        let data = self.transfer(Transfer::read(node, addr)).await?;
        // A read's outcome always carries the value.
        Ok(data.unwrap_or(SdoData::u32(0)))
    }
}

async fn read_node<B: Bus>(sdo: &mut Sdo<'_, B>, id: NodeId) -> Result<Found, ProbeError> {
    let device_type = sdo
        .upload(id, od::DEVICE_TYPE.sub(0))
        .await?
        .to_u32()
        .unwrap_or(0);
    let mut found = Found {
        device_type,
        ..Found::default()
    };
    for (i, slot) in found.identity.iter_mut().enumerate() {
        *slot = sdo
            .upload(id, od::IDENTITY.sub(i as u8 + 1))
            .await
            .ok()
            .and_then(|d| d.to_u32().ok());
    }
    if device_type & 0xFFFF == 402 {
        found.drive_modes = sdo
            .upload(id, od::SUPPORTED_DRIVE_MODES.sub(0))
            .await
            .ok()
            .and_then(|d| d.to_u32().ok());
    }
    Ok(found)
}

async fn read_mapping<B: Bus>(
    sdo: &mut Sdo<'_, B>,
    id: NodeId,
    index: Index,
) -> Result<Vec<u32>, ProbeError> {
    let count = sdo
        .upload(id, ObjectAddr { index, sub: 0 })
        .await?
        .to_u8()
        .unwrap_or(0);
    let mut entries = Vec::new();
    for sub in 1..=count.min(8) {
        let e = sdo
            .upload(id, ObjectAddr { index, sub })
            .await?
            .to_u32()
            .unwrap_or(0);
        entries.push(MappingEntry(e).0);
    }
    Ok(entries)
}

fn hex(v: Option<u32>) -> String {
    v.map_or_else(|| "—".into(), |v| format!("0x{v:08X}"))
}

/// Names of the modes set in a 0x6502 bit field.
fn modes(bits: u32) -> String {
    let names = [
        (0, "pp"),
        (1, "vl"),
        (2, "pv"),
        (3, "tq"),
        (5, "hm"),
        (6, "ip"),
        (7, "csp"),
        (8, "csv"),
        (9, "cst"),
    ];
    let mut v: Vec<String> = names
        .iter()
        .filter(|(b, _)| bits & (1 << b) != 0)
        .map(|(_, n)| (*n).to_string())
        .collect();
    if bits & 0xFFFF_0000 != 0 {
        v.push(format!("vendor 0x{:04X}", bits >> 16));
    }
    v.join(" ")
}
